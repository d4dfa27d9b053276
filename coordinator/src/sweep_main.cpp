// sweep: runs a grid of configurations through the coordinator and draws work-precision
// diagrams. One CSV row per run (every summary field plus the error against the reference
// trajectory of the scene, where tests/reference/ref_<scene>.csv exists), medians over the
// repetitions in the diagrams. `--rtol` runs the coordinator with error-controlled steps (docs/method.md
// 5.10), one curve over rtol. With the IDA peer built (SUNDIALS), `--ida-rtol` adds IDA-GGL runs of the
// same scenes through the same shared model. Every row is a job writing OUT/rows/<K>.csv: run here one after
// the other (the default, -j 1), by N processes of `sweep --job K` (-j N), or written as commands for GNU
// parallel and a Slurm array (--write-jobs DIR); sweep.csv is always their merge (--merge DIR), in the
// sequential order (docs/scaling.md).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "coordinator/builtin_modules.hpp"
#include "coordinator/process.hpp"
#include "coordinator/run.hpp"
#include "coordinator/sweep.hpp"
#include "module_link.hpp"
#include "report.hpp"
#include "sweep_parallel.hpp"
#include "scene_io/reference.hpp"
#include "stagger_core/model.hpp"
#include "stagger/cli_checks.hpp"
#include "stagger_core/error.hpp"
#ifdef STAGGER_HAVE_IDA
#include "ida_peer/ida_ggl.hpp"
#endif

namespace {

using namespace stagger;
namespace fs = std::filesystem;
using stagger::coordinator::Summary;
using Row = coordinator::SweepRow;
using coordinator::SweepOptions;

std::string g(double x) { return coordinator::sweep_number(x); }
std::string opt(const std::optional<double>& x) { return x ? g(*x) : ""; }

double median(std::vector<double> x) {
  std::sort(x.begin(), x.end());
  const std::size_t n = x.size();
  return n == 0 ? 0.0 : (n % 2 ? x[n / 2] : 0.5 * (x[n / 2 - 1] + x[n / 2]));
}

std::string find_gnuplot() {
  for (const char* dir : {"/usr/bin", "/usr/local/bin", "/bin"}) {
    const std::string p = std::string(dir) + "/gnuplot";
    if (::access(p.c_str(), X_OK) == 0) return p;
  }
  return {};
}

void add_options(CLI::App& app, SweepOptions& o) {
  app.add_option("--scene", o.scenes, "scene files")->delimiter(',');
  app.add_option("--constraint-solver", o.methods, "constraint solvers")->delimiter(',');
  app.add_option("--step", o.steps, "time steps h (s)")->delimiter(',');
  app.add_option("--eps", o.eps_list, "penalty parameters")->delimiter(',');
  app.add_option("--tol", o.tols, "pass tolerances")->delimiter(',');
  app.add_option("--max-passes", o.passes, "passes per step (1 = no iteration)")->delimiter(',');
  app.add_option("--predictor", o.predictors, "predictors 0..3")->delimiter(',');
  app.add_option("--iteration", o.iterations, "fixed-point, newton")->delimiter(',');
  app.add_option("--transport", o.transports, "direct, inproc, ipc, tcp")->delimiter(',');
  app.add_option("--extrapolate", o.extrapolations, "Richardson levels: 0 (off), 2, 3, 4 (runs at h, h/2, ...; h the coarsest)")
      ->delimiter(',');
  app.add_option("--end-time", o.end_time, "end time T (s) for every scene");
  app.add_option("--repeat", o.repeat, "repetitions of each run (medians in the diagrams)")
      ->check(wire::whole_number(1, 1'000'000, ""));
  app.add_option("--reference-dir", o.reference_dir, "where ref_<scene>.csv are");
  const CLI::Validator positive(
      [](std::string& text) -> std::string {
        char* end = nullptr;
        const double x = std::strtod(text.c_str(), &end);
        if (!text.empty() && *end == '\0' && std::isfinite(x) && x > 0.0) return {};
        return "must be a number > 0, got " + (text.empty() ? std::string("nothing") : text);
      },
      "FLOAT > 0");
  const CLI::Validator tolerance(
      [](std::string& text) -> std::string {
        char* end = nullptr;
        const double x = std::strtod(text.c_str(), &end);
        if (!text.empty() && *end == '\0' && x >= 0.0 && x < 1.0) return {};
        return "must be a number >= 0 and < 1 (0: fixed steps), got " + (text.empty() ? std::string("nothing") : text);
      },
      "FLOAT in [0, 1)");
  app.add_option("--rtol", o.rtols,
                 "error-controlled steps at these rtol (0: fixed steps); the first step is the scene's unless --step "
                 "is given, eps, tol and max passes chosen from rtol unless given; rows every 0.01 s")
      ->delimiter(',')
      ->check(tolerance);
  app.add_option("--ida-rtol", o.ida_rtols, "add IDA-GGL runs at these rtol = atol (> 0)")->delimiter(',')->check(positive);
  app.add_option("--simbody-accuracy", o.simbody_accuracies,
                 "add Simbody runs (simbody_peer beside this program, spatial scenes) at these accuracies (> 0)")
      ->delimiter(',')
      ->check(positive);
  app.add_flag("--ida-trajectories", o.ida_trajectories,
               "write each IDA-GGL run's t, q, v every 0.01 s to OUT/ida-<rtol>/ref_<scene>.csv (the format of "
               "tests/reference/, a --reference-dir; the first repetition)");
  app.add_option("--out", o.out, "output directory");
  app.add_flag("--report,!--no-report", o.report,
               "write OUT/report.html (default): the work-precision diagrams, a point's configuration on hover, offline");
}

class SweepProgress {
 public:
  explicit SweepProgress(std::size_t total) : total_(total), start_(std::chrono::steady_clock::now()) {}
  void tick() {
    ++done_;
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    if (elapsed > 3.0 && ::isatty(STDERR_FILENO)) {
      std::fprintf(stderr, "\r  sweep: %zu of %zu runs, %.0f s left   ", done_, total_,
                   elapsed / static_cast<double>(done_) * static_cast<double>(total_ - done_));
    }
  }
  void finish() const {
    if (done_ && ::isatty(STDERR_FILENO)) std::fprintf(stderr, "\r%60s\r", "");
  }

 private:
  std::size_t total_, done_ = 0;
  std::chrono::steady_clock::time_point start_;
};

// A peer's row without results: "ida-ggl" at rtol = atol `value`, or "simbody" at accuracy `value`.
Row peer_row(const std::string& scene, const std::string& peer, double value, int repeat) {
  const std::string label = peer == "ida-ggl" ? "IDA-GGL (dense)" : "Simbody (RK-Merson)";
  return Row{scene, peer, "in-process", "", label, "", 0.0, 0.0, 0.0, value, 0, 0, repeat, {}};
}

#ifdef STAGGER_HAVE_IDA
Row run_ida(const SweepOptions& o, const scene_model::LoadedScene& scene, double rtol, int repeat) {
  ida_peer::Result result;
  std::string trajectory;
  if (o.ida_trajectories && repeat == 0) {
    const std::string dir = o.out + "/ida-" + g(rtol);
    fs::create_directories(dir);
    trajectory = dir + "/ref_" + scene.scene.name() + ".csv";
  }
  try {
    result = ida_peer::run_ida_ggl(scene, rtol, o.end_time, coordinator::sweep_reference(o, scene.scene.name()), trajectory);
  } catch (const Error& e) {
    result.status = e.what();  // IDA could not be set up for this run; the sweep goes on
  }
  Row row = peer_row(scene.scene.name(), "ida-ggl", rtol, repeat);
  row.status = row.s.status = result.status;
  row.s.steps = result.steps;
  row.s.rejected_steps = result.failed_steps;
  row.s.wall_time_s = result.wall_time_s;
  row.s.max_constraint_violation = result.max_constraint_violation;
  row.s.max_energy_drift = result.max_energy_drift;
  row.s.trajectory_error_max = result.trajectory_error_max;
  row.s.trajectory_error_end = result.trajectory_error_end;
  row.s.passes_mean = result.newton_iterations_per_step;
  return row;
}
#endif

// A Simbody peer run (simbody_peer, docs/performance.md "Against Simbody") as a row: its summary.json, and
// its trajectory against the sweep's reference, as for the other rows. A run that fails is a row with its status.
Row run_simbody(const SweepOptions& o, const std::string& scene_file, const scene_model::LoadedScene& scene, double accuracy,
                int repeat) {
  const std::string name = scene.scene.name();
  const std::string dir = o.out + "/runs/simbody-" + name + "-" + g(accuracy) + "-r" + std::to_string(repeat);
  Row row = peer_row(name, "simbody", accuracy, repeat);
  std::vector<std::string> argv{coordinator::self_dir() + "/simbody_peer", "--scene", scene_file, "--accuracy", g(accuracy), "--out", dir};
  if (o.end_time) argv.insert(argv.end(), {"--end-time", g(*o.end_time)});
  coordinator::ChildProcess peer("simbody_peer", argv);
  const std::string how = peer.stop(std::chrono::milliseconds(3600 * 1000));
  row.status = how == "exited with status 0" ? "ok" : "simbody_peer " + how + " (its message is on stderr)";
  if (row.status != "ok") return row;
  std::ifstream in(dir + "/summary.json");
  std::string line;
  while (std::getline(in, line)) {
    const auto colon = line.find("\": ");
    if (colon == std::string::npos) continue;
    const std::string key = line.substr(line.find('"') + 1, colon - line.find('"') - 1);
    const double value = std::strtod(line.c_str() + colon + 3, nullptr);
    if (key == "steps") row.s.steps = static_cast<std::int64_t>(value);
    if (key == "wall_time_s") row.s.wall_time_s = value;
    if (key == "max_constraint_violation") row.s.max_constraint_violation = value;
    if (key == "max_energy_drift") row.s.max_energy_drift = value;
  }
  row.s.status = row.status;
  const std::string reference = coordinator::sweep_reference(o, name);
  if (reference.empty()) return row;
  const scene_model::Model model(scene.description());
  const scene_model::Reference ref(reference, model.coordinate_names());
  const coordinator::CsvTable csv = coordinator::read_csv(dir + "/trajectory.csv", {});
  for (const std::vector<double>& cells : csv.numbers) {
    Eigen::VectorXd q(model.nq());
    for (int j = 0; j < model.nq(); ++j) q[j] = cells[static_cast<std::size_t>(1 + j)];
    const double err = ref.error(cells[0], q);
    if (err < 0) continue;
    row.s.trajectory_error_max = std::max(row.s.trajectory_error_max.value_or(0.0), err);
    row.s.trajectory_error_end = err;
  }
  return row;
}

// The peers' rows of each repetition (coordinator::SweepPeers): for each scene IDA-GGL's (where built),
// then Simbody's. Their scenes are loaded once, when a peer row first needs one.
coordinator::SweepPeers make_peers(const SweepOptions& o) {
  std::size_t ida = 0;
#ifdef STAGGER_HAVE_IDA
  ida = o.ida_rtols.size();
#endif
  const std::size_t per_scene = ida + o.simbody_accuracies.size();
  auto scenes = std::make_shared<std::map<std::string, scene_model::LoadedScene>>();
  auto scene = [scenes](const std::string& file) -> const scene_model::LoadedScene& {
    auto it = scenes->find(file);
    if (it == scenes->end()) it = scenes->emplace(file, scene_model::load_scene_file(file)).first;
    return it->second;
  };
  coordinator::SweepPeers peers;
  peers.per_repeat = o.scenes.size() * per_scene;
  peers.describe = [=, &o](int r, std::size_t k) {
    const std::size_t j = k % per_scene;
    const std::string name = scene(o.scenes[k / per_scene]).scene.name();
    return j < ida ? peer_row(name, "ida-ggl", o.ida_rtols[j], r) : peer_row(name, "simbody", o.simbody_accuracies[j - ida], r);
  };
  peers.run = [=, &o](int r, std::size_t k) {
    const std::size_t j = k % per_scene;
    const std::string& file = o.scenes[k / per_scene];
#ifdef STAGGER_HAVE_IDA
    if (j < ida) return run_ida(o, scene(file), o.ida_rtols[j], r);
#endif
    return run_simbody(o, file, scene(file), o.simbody_accuracies[j - ida], r);
  };
  return peers;
}

// A point of a curve: the wall times of its repetitions (their median is plotted) and its first row.
struct CurvePoint {
  std::vector<double> wall;
  Row first;
};
using Curves = std::map<std::string, std::map<std::string, std::map<double, CurvePoint>>>;  // scene -> label -> h or rtol

Curves make_curves(const std::vector<Row>& rows) {
  Curves curves;
  for (const Row& r : rows) {
    if (!coordinator::finished(r.status)) continue;  // with warnings: plotted, and counted below
    CurvePoint& p = curves[r.scene][r.label][r.rtol > 0.0 ? r.rtol : r.h];
    if (p.wall.empty()) p.first = r;
    p.wall.push_back(r.s.wall_time_s);
  }
  return curves;
}

// One scene's diagrams: a .dat per curve, one gnuplot script, run.
void draw_scene(const SweepOptions& o, const std::string& gnuplot, const std::string& scene,
                const std::map<std::string, std::map<double, CurvePoint>>& labels) {
  const std::string& out = o.out;
  std::string gp_error, gp_phi, gp_passes;
  int index = 0;
  for (const auto& [label, points] : labels) {
    const std::string dat = out + "/" + scene + "_" + std::to_string(index++) + ".dat";
    std::ofstream d(dat);
    d << "# " << label << "\n# wall_s traj_error_max max_abs_phi passes_mean h_or_rtol\n";
    for (const auto& [param, p] : points) {
      d << g(median(p.wall)) << ' ' << opt(p.first.s.trajectory_error_max) << ' ' << g(p.first.s.max_constraint_violation)
        << ' ' << g(p.first.s.passes_mean) << ' ' << g(param) << '\n';
    }
    const std::string sep = gp_error.empty() ? "" : ", ";
    gp_error += sep + "'" + dat + "' using 1:2 with linespoints lw 2 title '" + label + "'";
    gp_phi += sep + "'" + dat + "' using 1:($3 > 0 ? $3 : 1e-16) with linespoints lw 2 title '" + label + "'";
    if (points.begin()->second.first.rtol == 0.0) {  // h on the x axis: not for IDA or error control
      gp_passes += (gp_passes.empty() ? "" : ", ") + std::string("'") + dat + "' using 5:4 with linespoints lw 2 title '" +
                   label + "'";
    }
  }
  if (gnuplot.empty()) return;
  const std::string script = out + "/" + scene + ".gp";
  std::ofstream gp(script);
  gp << "set terminal pngcairo size 900,600 noenhanced\nset grid\nset key below\nset logscale xy\n"
     << "set format x '%.0e'\nset format y '%.0e'\n"
     << "set output '" << out << "/wp_error_" << scene << ".png'\n"
     << "set title '" << scene << ": trajectory error against wall time (median of " << o.repeat << ")'\n"
     << "set xlabel 'wall time (s)'\nset ylabel 'max abs q error against the reference'\nplot " << gp_error << "\n"
     << "set output '" << out << "/wp_phi_" << scene << ".png'\n"
     << "set title '" << scene << ": max abs Phi against wall time'\nset ylabel 'max abs Phi'\nplot " << gp_phi << "\n";
  if (!gp_passes.empty()) {
    gp << "set output '" << out << "/passes_" << scene << ".png'\nunset logscale y\nset format y '%g'\n"
       << "set title '" << scene << ": passes per step against h'\nset xlabel 'h (s)'\nset ylabel 'mean passes per step'\n"
       << "plot " << gp_passes << "\n";
  }
  gp.close();
  coordinator::ChildProcess child("gnuplot", {gnuplot, script});
  const std::string how = child.stop(std::chrono::milliseconds(60000));
  if (how != "exited with status 0") std::fprintf(stderr, "sweep: gnuplot %s on %s\n", how.c_str(), script.c_str());
}

// How this sweep runs (the command line's choice).
struct Mode {
  int workers = 1;                  // -j
  std::optional<std::int64_t> job;  // --job K
  std::string write_jobs, merge;    // --write-jobs DIR, --merge DIR
  std::int64_t job_timeout_s = 86'400;
};

void add_mode_options(CLI::App& app, Mode& m) {
  auto* j = app.add_option("-j,--jobs", m.workers,
                           "run the grid on N local processes (sweep --job K each); the same rows as a sequential sweep")
                ->check(wire::whole_number(1, 1024, ""));
  auto* job = app.add_option("--job", m.job, "run only job K (line K + 1 of OUT/jobs.txt) into OUT/rows/K.csv")
                  ->check(wire::whole_number(0, 1'000'000'000, ""));
  auto* write = app.add_option("--write-jobs", m.write_jobs,
                               "write DIR/jobs.txt (a command per job, for GNU parallel) and DIR/slurm.sh (a Slurm "
                               "array) and run nothing; then sweep --merge DIR");
  auto* merge = app.add_option("--merge", m.merge,
                               "rebuild DIR/sweep.csv, the diagrams and report.html from DIR/rows/ (the jobs of DIR/jobs.txt)");
  app.add_option("--job-timeout", m.job_timeout_s, "with -j: a job still running after this many seconds is killed")
      ->check(wire::whole_number(1, 86'400 * 30, "seconds"));
  j->excludes(job)->excludes(write)->excludes(merge);
  job->excludes(write)->excludes(merge);
  write->excludes(merge);
}

// After the rows: sweep.csv merged from OUT/rows/ in the sequential order, the diagrams, report.html, and the
// exit status (0 every run ok, 1 any failed or a job wrote no row, 128 + the signal when interrupted).
int finish(SweepOptions o, std::size_t jobs) {
  const coordinator::SweepMerge merge = coordinator::merge_sweep_rows(o.out, jobs);
  const std::vector<Row> rows = coordinator::read_sweep_csv(o.out + "/sweep.csv");
  o.repeat = 1;  // the diagrams' "median of": the repetitions in sweep.csv (--merge knows no --repeat)
  for (const Row& r : rows) o.repeat = std::max(o.repeat, r.repeat + 1);
  const std::string gnuplot = find_gnuplot();
  for (const auto& [scene, labels] : make_curves(rows)) draw_scene(o, gnuplot, scene, labels);
  std::fprintf(stderr, "sweep: %zu runs -> %s/sweep.csv%s\n", rows.size(), o.out.c_str(),
               gnuplot.empty() ? " (no gnuplot: no diagrams)" : " and the diagrams wp_*.png, passes_*.png");
  if (o.report) {
    try {
      std::fprintf(stderr, "sweep: report %s\n", coordinator::write_sweep_report(o.out).c_str());
    } catch (const std::exception& e) {
      std::fprintf(stderr, "sweep: warning: no report.html: %s (sweep.csv and the diagrams stand)\n", e.what());
    }
  }
  const auto warned = std::count_if(rows.begin(), rows.end(), [](const Row& r) { return coordinator::has_warnings(r.status); });
  if (warned > 0) {
    std::fprintf(stderr, "sweep: %lld of %zu runs finished with non-converged steps (status ok_with_warnings, column "
                         "nonconverged_steps of sweep.csv)\n", static_cast<long long>(warned), rows.size());
  }
  if (!merge.missing.empty()) {
    std::string list;
    for (std::size_t k = 0; k < merge.missing.size() && k < 20; ++k) list += (k ? ", " : "") + std::to_string(merge.missing[k]);
    std::fprintf(stderr, "sweep: %zu of %zu jobs wrote no row (%s/rows/K.csv), not in sweep.csv: %s%s (the command of job "
                         "K is line K + 1 of %s/jobs.txt)\n", merge.missing.size(), jobs, o.out.c_str(), list.c_str(),
                 merge.missing.size() > 20 ? ", ..." : "", o.out.c_str());
  }
  if (coordinator::interrupt_signal() != 0) return 128 + coordinator::interrupt_signal();
  const auto failed = std::count_if(rows.begin(), rows.end(), [](const Row& r) { return !coordinator::finished(r.status); });
  if (failed == 0) return merge.missing.empty() ? 0 : 1;
  const Row& first = *std::find_if(rows.begin(), rows.end(), [](const Row& r) { return !coordinator::finished(r.status); });
  std::fprintf(stderr, "sweep: %lld of %zu runs failed (the status column of %s/sweep.csv); the first, %s %s h=%s: %s\n",
               static_cast<long long>(failed), rows.size(), o.out.c_str(), first.scene.c_str(), first.label.c_str(),
               g(first.h).c_str(), first.status.c_str());
  return 1;
}

// --job K: one row into OUT/rows/K.csv. Exit status 0 when it ended ok, 1 when it failed, 128 + the signal
// when interrupted, 2 for a K past the sweep's jobs.
int run_one_job(const SweepOptions& o, const coordinator::SweepJobs& jobs, std::size_t job) {
  if (job >= jobs.size()) {
    std::fprintf(stderr, "sweep: --job %zu: out of range: this sweep has %zu jobs, 0 to %zu (--repeat %d x %zu runs)\n", job,
                 jobs.size(), jobs.size() == 0 ? 0 : jobs.size() - 1, o.repeat, jobs.per_repeat());
    return 2;
  }
  fs::create_directories(o.out + "/runs");
  const Row row = jobs.run(job, coordinator::use_builtin_modules);
  coordinator::write_sweep_row_file(o.out, job, row);
  if (coordinator::interrupt_signal() != 0) return 128 + coordinator::interrupt_signal();
  return coordinator::finished(row.status) ? 0 : 1;
}

// Every mode but --merge: the grid's jobs run here (-j 1), by N processes (-j N), one (--job K), or
// written down for GNU parallel and Slurm (--write-jobs).
int run_mode(SweepOptions& o, const Mode& m) {
  if (!m.write_jobs.empty()) o.out = m.write_jobs;
  const coordinator::SweepPeers peers = make_peers(o);
  const coordinator::SweepJobs jobs(o, peers);
  if (m.job) return run_one_job(o, jobs, static_cast<std::size_t>(*m.job));
  fs::remove_all(o.out + "/rows");  // a row left by an earlier sweep in this folder is not this sweep's
  fs::create_directories(o.out);
  const std::vector<std::string> argv = coordinator::sweep_job_argv(o, o.out);
  coordinator::write_sweep_jobs(o.out, argv, jobs.size(), !m.write_jobs.empty());
  if (!m.write_jobs.empty()) {
    std::fprintf(stderr, "sweep: %zu jobs -> %s/jobs.txt (GNU parallel: parallel -j N :::: %s/jobs.txt) and %s/slurm.sh "
                         "(sbatch); then: sweep --merge %s\n", jobs.size(), o.out.c_str(), o.out.c_str(), o.out.c_str(),
                 o.out.c_str());
    return 0;
  }
  SweepProgress progress(jobs.size());
  if (m.workers > 1) {
    coordinator::run_sweep_parallel(jobs, o.out, argv, m.workers, std::chrono::seconds(m.job_timeout_s),
                                    [&] { progress.tick(); });
  } else {
    coordinator::run_sweep_jobs(jobs, o.out, coordinator::use_builtin_modules, [&] { progress.tick(); });
  }
  progress.finish();
  return finish(o, jobs.size());
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Stagger sweep: a grid of runs, one CSV row each, and work-precision diagrams (gnuplot).", "sweep"};
  app.footer("Exit status: 0 when every run ended ok; 1 when any run failed or was refused (sweep.csv and the diagrams "
             "are still written, the status column says why; stderr says how many) or a job wrote no row; 2 for bad "
             "options or a scene that does not load; 128 + the signal when interrupted (the rows so far are kept).");
  SweepOptions o;
  Mode mode;
  add_options(app, o);
  add_mode_options(app, mode);
  CLI11_PARSE(app, argc, argv);
  o.step_given = app.count("--step") > 0;
  o.eps_given = app.count("--eps") > 0;
  o.tol_given = app.count("--tol") > 0;
  o.passes_given = app.count("--max-passes") > 0;
#ifndef STAGGER_HAVE_IDA
  if (!o.ida_rtols.empty()) {
    std::fprintf(stderr, "sweep: this build has no IDA peer (install libsundials-dev: bash scripts/setup-peer.sh)\n");
    return 2;
  }
#endif
  if (!o.simbody_accuracies.empty() && !fs::exists(coordinator::self_dir() + "/simbody_peer")) {
    std::fprintf(stderr, "sweep: this build has no Simbody peer (install libsimbody-dev: bash scripts/setup-peer.sh)\n");
    return 2;
  }
  coordinator::install_interrupt_handlers();  // a signal ends the run in progress; the rows so far are kept
  try {
    if (!mode.merge.empty()) {
      for (const CLI::Option* option : app.get_options()) {
        const std::string name = option->get_name();
        if (option->count() > 0 && name != "--merge" && name != "--report") {
          std::fprintf(stderr, "sweep: --merge takes the sweep from DIR/jobs.txt and DIR/rows/: %s cannot go with it\n",
                       name.c_str());
          return 2;
        }
      }
      o.out = mode.merge;
      return finish(o, coordinator::read_sweep_job_count(o.out));
    }
    return run_mode(o, mode);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "\nsweep: %s\n", e.what());
    return 2;
  }
}
