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
  /// Error(io) naming the file and errno when the rows cannot be written; the file then ends on
  /// its last whole row and nothing more is written.
  void flush();
  /// 1-based column of max_abs_phi (for gnuplot).
  int max_abs_phi_column() const { return max_abs_phi_column_; }

 private:

  static constexpr std::size_t kFlushBytes = 64 * 1024;  // pending rows written when they pass this
  int fd_ = -1;               // each flush writes whole rows with write(2)
  std::string pending_;       // complete rows not yet written
  std::size_t written_ = 0;   // bytes of whole rows in the file
  std::size_t lines_ = 0;     // lines in the file (the header and the rows)
  std::size_t pending_lines_ = 0;  // lines in pending_
  bool failed_ = false;       // a write failed: the file was cut back to written_, nothing more is written
  std::chrono::steady_clock::time_point last_flush_;
  std::string path_;
  bool energy_;
  std::size_t all_rows_ = 0;
  std::vector<double> all_lambda_, all_phi_;  // row's, sized once
  int max_abs_phi_column_ = 0;
};

/// Writes text to path, replacing it; on failure removes it and throws Error(io) naming it and errno.
void write_file(const std::string& path, const std::string& text);

/// summary.json's text.
std::string summary_json(const Summary& s);

/// summary.json, held for the run's life. Created at the start with the scene, status "running" and
/// the coordinator's pid, padded with spaces to kReserve bytes; the final summary is written over
/// those bytes, so a full disk during the run still leaves room for it.
class SummaryFile {
 public:
  static constexpr std::size_t kReserve = 16384;
  /// Error(io) naming the file and errno when it cannot be created or reserved (then it is removed).
  SummaryFile(std::string path, const std::string& scene);
  ~SummaryFile();
  SummaryFile(const SummaryFile&) = delete;
  SummaryFile& operator=(const SummaryFile&) = delete;
  /// Replaces the file's content by s; Error(io) naming the file and errno.
  void write(const Summary& s);

 private:
  std::string path_;
  int fd_ = -1;
};

void write_summary(const std::string& path, const Summary& s);

/// Draws constraint_violation.png with gnuplot; returns the PNG path or why there is none.
std::string plot_violation(const std::string& out_dir, const std::string& title, int column);

}  // namespace stagger::coordinator
