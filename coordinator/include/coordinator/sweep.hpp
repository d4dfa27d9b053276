// The sweep tool's grid as a library: every combination of the given settings, run through the coordinator,
// one row each (sweep.csv). Each row is a job (SweepJobs) that writes OUT/rows/<K>.csv; sweep.csv is their
// merge in the sequential order, whichever processes ran them. The sweep executable (sweep_main.cpp) adds
// its command line, the IDA-GGL and Simbody runs, the gnuplot diagrams, and the jobs run by other processes
// (-j N, GNU parallel, Slurm: sweep_parallel.hpp); the Python module's stagger.sweep runs the same grid.
#pragma once

#include <cstddef>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "coordinator/run.hpp"
#include "scene_io/scene.hpp"

namespace stagger::coordinator {

/// What a sweep asks for: the lists whose every combination is run.
struct SweepOptions {
  std::vector<std::string> scenes{"scenes/pendulum.pbtxt"}, methods{"staggered"}, iterations{"fixed-point"},
      transports{"direct"};
  std::vector<double> steps{0.01}, eps_list{1e-8}, tols{1e-10}, rtols{0.0}, ida_rtols;
  std::vector<double> simbody_accuracies;  // the sweep tool only: Simbody peer runs (simbody_peer beside it)
  std::vector<int> passes{30}, predictors{1}, extrapolations{0};
  std::optional<double> end_time;
  int repeat = 3;
  std::string out = "results/sweep", reference_dir = "tests/reference";
  bool ida_trajectories = false;
  bool report = true;  // OUT/report.html: the diagrams, interactive
  // Given on the command line: with rtol > 0 the coordinator chooses h's first value from the scene and
  // eps, tol, max_passes from the tolerance unless they are given (docs/method.md 5.10).
  bool step_given = false, eps_given = false, tol_given = false, passes_given = false;
};

/// One configuration of the grid.
struct SweepConfig {
  std::string scene_file, method, transport, iteration;
  double h, eps, tol;
  int max_passes, predictor;
  int extrapolate;
  double rtol;  // 0: fixed steps
};

/// One run's row of sweep.csv.
struct SweepRow {
  std::string scene, method, transport, iteration, label, status;
  double h = 0, eps = 0, tol = 0, rtol = 0;
  int max_passes = 0, predictor = 0, repeat = 0;
  Summary s;
};

/// The grid: every combination, for every scene, in the sweep tool's order.
std::vector<SweepConfig> make_sweep_grid(const SweepOptions& o);

/// The curve label of each configuration: the method and the dimensions that vary (h is the
/// curve's parameter; rtol that of an error-controlled curve, whose first step h0 is then named).
class SweepLabeller {
 public:
  explicit SweepLabeller(const std::vector<SweepConfig>& grid);
  std::string operator()(const SweepConfig& c) const;

 private:
  bool eps_ = false, tol_ = false, pass_ = false, pred_ = false, it_ = false, tr_ = false, h_ = false;
};

/// Sets up the modules of a run (use_builtin_modules, where they are).
using ModuleSetup = std::function<void(RunOptions&)>;

/// o.reference_dir/ref_<name>.csv where it exists, else "".
std::string sweep_reference(const SweepOptions& o, const std::string& name);

/// One configuration's run (into o.out/runs/<index>); a refused configuration is a row with its reason.
SweepRow run_sweep_config(const SweepOptions& o, const SweepConfig& c, const scene_model::LoadedScene& scene,
                          const std::string& label, int repeat, std::size_t index, const ModuleSetup& modules);

/// The runs a sweep adds to each repetition beside the grid's (the sweep tool's IDA-GGL and Simbody rows):
/// how many, the k-th of repetition r as a row without results (its settings: `describe`), and its run.
struct SweepPeers {
  std::size_t per_repeat = 0;
  std::function<SweepRow(int repeat, std::size_t k)> describe, run;
};

/// The rows of a sweep as jobs, in sweep.csv's order: for each repetition the grid, then the peers' rows.
/// Job K is the K-th row of a sequential sweep and runs into o.out/runs/<K>, whichever process runs it
/// (`sweep -j N`, a line of OUT/jobs.txt for GNU parallel, a Slurm array task). Loads the scenes once.
class SweepJobs {
 public:
  /// Throws stagger::Error(bad_scene) for a scene that does not load.
  SweepJobs(const SweepOptions& o, SweepPeers peers);
  std::size_t size() const { return static_cast<std::size_t>(o_.repeat) * per_repeat(); }
  std::size_t per_repeat() const { return grid_.size() + peers_.per_repeat; }
  /// Job `job`'s row (a refused configuration is a row with its reason). Throws std::out_of_range naming
  /// the job and the range for job >= size().
  SweepRow run(std::size_t job, const ModuleSetup& modules) const;
  /// Job `job`'s row without results: its settings and `status` (a job that wrote no row).
  SweepRow describe(std::size_t job, const std::string& status) const;
  /// A guess of job `job`'s cost, to start the long ones first: its steps, T / h (the first step of an
  /// error-controlled run; times the runs of an extrapolated one); a peer's row, whose cost is unknown, +infinity.
  double cost(std::size_t job) const;

 private:
  void check(std::size_t job) const;
  SweepOptions o_;
  std::vector<SweepConfig> grid_;
  SweepLabeller label_;
  std::map<std::string, scene_model::LoadedScene> loaded_;
  SweepPeers peers_;
};

/// Every job in order, in this process (the sequential sweep): each row is written to out_dir/rows/<K>.csv
/// as it comes (out_dir/rows is emptied first) and returned; `tick` is called after every run. Stops after
/// the run in progress when a signal asked to (interrupt_signal).
std::vector<SweepRow> run_sweep_jobs(const SweepJobs& jobs, const std::string& out_dir, const ModuleSetup& modules,
                                     const std::function<void()>& tick = {});

/// run_sweep_jobs of SweepJobs(o, peers) into o.out. Throws stagger::Error(bad_scene) for a scene that does not load.
std::vector<SweepRow> run_sweep(const SweepOptions& o, const ModuleSetup& modules, const SweepPeers& peers,
                                const std::function<void()>& tick = {});

/// sweep.csv's first line (no newline).
std::string sweep_csv_header();
/// A row as sweep.csv's line (no newline).
std::string sweep_csv_line(const SweepRow& row);

/// out_dir/rows/<job>.csv: sweep.csv's header and the row, written whole (a temporary file renamed).
void write_sweep_row_file(const std::string& out_dir, std::size_t job, const SweepRow& row);

/// What merge_sweep_rows found.
struct SweepMerge {
  std::size_t rows = 0;
  std::vector<std::size_t> missing;  // jobs that wrote no row, in order
};

/// Writes out_dir/sweep.csv from out_dir/rows/0.csv ... <jobs - 1>.csv, in that order (the order of a
/// sequential sweep; each line as its job wrote it). A job without its file is left out and named in
/// `missing`. Throws Error(io) naming the file for a row file that is not one row under sweep.csv's header.
SweepMerge merge_sweep_rows(const std::string& out_dir, std::size_t jobs);

/// sweep.csv read back: the columns write_sweep_csv writes, into rows (us_per_step is not kept: it follows
/// from wall_time_s and steps). Throws Error(io) naming the file and line for a line it cannot read.
std::vector<SweepRow> read_sweep_csv(const std::string& path);

/// Writes sweep.csv: one row per run.
void write_sweep_csv(const std::string& path, const std::vector<SweepRow>& rows);

/// Writes out_dir/report.html for a sweep from out_dir/sweep.csv (the run report's page, coordinator/src/report.hpp).
/// Throws Error naming the file. Returns the report's path.
std::string write_sweep_report(const std::string& out_dir);

/// "%.6g".
std::string sweep_number(double x);

}  // namespace stagger::coordinator
