// Internal: the coordinator's outputs (trajectory.csv, summary.json, the plot) and the reference.
#pragma once

#include <chrono>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "scene_io/reference.hpp"
#include "coordinator/run.hpp"
#include "stagger_core/model.hpp"

namespace stagger::coordinator {

using scene_model::Reference;

/// The output folder's lock, held for the run's life: OUT/.lock, flock'ed (released by the kernel
/// when the process ends, however it ends) and holding the pid of its run.
class OutputLock {
 public:
  /// Takes the lock of `dir`, or throws Error(io) naming the pid of the run that holds it. Then, unless
  /// `resume`, refuses a folder that holds the results of another scene (summary.json's "scene"), and
  /// says on stderr when it replaces the results of an earlier run of the same scene.
  OutputLock(const std::string& dir, const std::string& scene, bool resume);
  ~OutputLock();
  OutputLock(const OutputLock&) = delete;
  OutputLock& operator=(const OutputLock&) = delete;

 private:
  int fd_ = -1;
};

/// trajectory.csv: t, q (n), v (n), lambda and phi of every row of the scene (0 where a row is not
/// active), max_abs_phi, passes, active_rows, cond_s (max over the step's passes; 0: not computed),
/// events[, energy].
class TrajectoryWriter {
 public:
  /// resume_after >= 0: keep the rows of an existing file up to that time and append after them.
  TrajectoryWriter(const std::string& path, const scene_model::Model& model, bool energy, double resume_after = -1.0);
  ~TrajectoryWriter();
  TrajectoryWriter(const TrajectoryWriter&) = delete;
  TrajectoryWriter& operator=(const TrajectoryWriter&) = delete;

  /// lambda, phi (m): the active rows; row_ids (m) their indices among all rows.
  void row(double t, const Eigen::VectorXd& q, const Eigen::VectorXd& v, const Eigen::VectorXd& lambda,
           const Eigen::VectorXd& phi, const std::vector<int>& row_ids, int passes, double cond_s,
           const std::string& events, double energy);
  void flush();
  /// 1-based column of max_abs_phi (for gnuplot).
  int max_abs_phi_column() const { return max_abs_phi_column_; }

 private:
  void append(const char* format, double x);

  std::FILE* file_ = nullptr;  // unbuffered: each flush writes whole rows in one write
  std::string pending_;        // complete rows not yet written
  std::chrono::steady_clock::time_point last_flush_;
  std::string path_;
  bool energy_;
  std::size_t all_rows_ = 0;
  int max_abs_phi_column_ = 0;
};

void write_summary(const std::string& path, const Summary& s);

/// Draws constraint_violation.png with gnuplot; returns the PNG path or why there is none.
std::string plot_violation(const std::string& out_dir, const std::string& title, int column);

}  // namespace stagger::coordinator
