// A sweep's jobs run by other processes (sweep_parallel.hpp).
#include "sweep_parallel.hpp"

#include <signal.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <thread>

#include "coordinator/process.hpp"
#include "module_link.hpp"
#include "stagger_core/error.hpp"

namespace stagger::coordinator {

namespace fs = std::filesystem;

namespace {

// Exactly: a job's grid is the same doubles as this sweep's (%.17g reads back to the same bits).
std::string exact(double x) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

template <class T, class F>
void add_list(std::vector<std::string>& argv, const char* flag, const std::vector<T>& values, F text) {
  if (values.empty()) return;
  std::string joined;
  for (const T& v : values) joined += (joined.empty() ? "" : ",") + text(v);
  argv.insert(argv.end(), {flag, joined});
}

std::string absolute(const std::string& path) { return fs::absolute(path).lexically_normal().string(); }

}  // namespace

std::vector<std::string> sweep_job_argv(const SweepOptions& o, const std::string& out_dir) {
  std::vector<std::string> argv{self_dir() + "/sweep"};
  const auto same = [](const std::string& s) { return s; };
  const auto whole = [](int x) { return std::to_string(x); };
  add_list(argv, "--scene", o.scenes, absolute);
  add_list(argv, "--constraint-solver", o.methods, same);
  add_list(argv, "--iteration", o.iterations, same);
  add_list(argv, "--transport", o.transports, same);
  // Given or not matters with rtol > 0 (the coordinator chooses them from rtol unless given): passed as given.
  if (o.step_given) add_list(argv, "--step", o.steps, exact);
  if (o.eps_given) add_list(argv, "--eps", o.eps_list, exact);
  if (o.tol_given) add_list(argv, "--tol", o.tols, exact);
  if (o.passes_given) add_list(argv, "--max-passes", o.passes, whole);
  add_list(argv, "--predictor", o.predictors, whole);
  add_list(argv, "--extrapolate", o.extrapolations, whole);
  add_list(argv, "--rtol", o.rtols, exact);
  add_list(argv, "--ida-rtol", o.ida_rtols, exact);
  add_list(argv, "--simbody-accuracy", o.simbody_accuracies, exact);
  if (o.end_time) argv.insert(argv.end(), {"--end-time", exact(*o.end_time)});
  if (o.ida_trajectories) argv.emplace_back("--ida-trajectories");
  argv.insert(argv.end(), {"--repeat", std::to_string(o.repeat), "--reference-dir", absolute(o.reference_dir), "--out",
                           absolute(out_dir)});
  return argv;
}

std::string shell_line(const std::vector<std::string>& argv) {
  std::string line;
  for (const std::string& word : argv) {
    const bool plain = !word.empty() && word.find_first_not_of(
        "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-+=.,/:@%") == std::string::npos;
    std::string quoted = "'";
    for (char c : word) quoted += c == '\'' ? std::string("'\\''") : std::string(1, c);
    line += (line.empty() ? "" : " ") + (plain ? word : quoted + "'");
  }
  return line;
}

void write_sweep_jobs(const std::string& out_dir, const std::vector<std::string>& argv, std::size_t jobs, bool slurm) {
  const std::string command = shell_line(argv);
  const std::string path = out_dir + "/jobs.txt";
  std::ofstream list(path);
  for (std::size_t k = 0; k < jobs; ++k) list << command << " --job " << k << '\n';
  if (!list) throw Error(ErrorCode::io, path + ": could not be written");
  const std::string script = out_dir + "/slurm.sh";
  if (!slurm) {
    fs::remove(script);  // an earlier --write-jobs's, for other jobs
    return;
  }
  std::ofstream sh(script);
  sh << "#!/bin/bash\n"
     << "# A Slurm job array: task K runs job K of the sweep (line K + 1 of jobs.txt) and writes rows/K.csv.\n"
     << "# Submit: sbatch " << shell_line({absolute(script)}) << "   then, when every task has ended:\n"
     << "#   " << shell_line({argv.front(), "--merge", absolute(out_dir)}) << "\n"
     << "# (or: sbatch --dependency=afterany:<array job id> --wrap '<that merge command>').\n"
     << "# Transport direct runs in one process; ipc and tcp runs start two module processes more.\n"
     << "#SBATCH --job-name=stagger-sweep\n"
     << "#SBATCH --array=0-" << (jobs == 0 ? 0 : jobs - 1) << "\n"
     << "#SBATCH --ntasks=1\n#SBATCH --cpus-per-task=1\n"
     << "#SBATCH --output=" << absolute(out_dir) << "/logs/%a.log\n"
     << "mkdir -p " << shell_line({absolute(out_dir) + "/logs"}) << "\n"
     << "exec " << command << " --job \"$SLURM_ARRAY_TASK_ID\"\n";
  if (!sh) throw Error(ErrorCode::io, script + ": could not be written");
  fs::create_directories(out_dir + "/logs");  // Slurm opens --output before the script runs
  fs::permissions(script, fs::perms::owner_exec | fs::perms::group_exec, fs::perm_options::add);
}

std::size_t read_sweep_job_count(const std::string& out_dir) {
  const std::string path = out_dir + "/jobs.txt";
  std::ifstream in(path);
  if (!in) {
    throw Error(ErrorCode::io, path + ": cannot be read (--merge takes the folder of a sweep: its --out, or the "
                               "--write-jobs folder)");
  }
  std::size_t jobs = 0;
  for (std::string line; std::getline(in, line);) jobs += line.empty() ? 0 : 1;
  return jobs;
}

namespace {

struct Worker {
  std::size_t job;
  std::unique_ptr<ChildProcess> child;
  std::chrono::steady_clock::time_point deadline;
};

// A job whose process has ended (`how`): its row, or one saying how it ended.
void close_job(const SweepJobs& jobs, const std::string& out_dir, std::size_t job, const std::string& how) {
  if (fs::exists(out_dir + "/rows/" + std::to_string(job) + ".csv")) return;
  const std::string what = interrupt_signal() != 0 ? "interrupted: " : "failed: ";
  write_sweep_row_file(out_dir, job, jobs.describe(job, what + "sweep --job " + std::to_string(job) + " " + how +
                                                          " and wrote no row (its message is on stderr)"));
}

}  // namespace

void run_sweep_parallel(const SweepJobs& jobs, const std::string& out_dir, const std::vector<std::string>& argv,
                        int workers, std::chrono::seconds timeout, const std::function<void()>& tick) {
  using clock = std::chrono::steady_clock;
  std::vector<std::size_t> order(jobs.size());  // the long jobs first: the last to end are short ones
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return jobs.cost(a) > jobs.cost(b); });
  std::vector<Worker> running;
  std::size_t next = 0;
  bool stopping = false;
  while (true) {
    if (interrupt_signal() != 0 && !stopping) {  // no job starts; the running ones end their runs
      stopping = true;
      for (Worker& w : running) {
        ::kill(w.child->pid(), SIGINT);
        w.deadline = std::min(w.deadline, clock::now() + std::chrono::seconds(30));
      }
    }
    while (!stopping && static_cast<int>(running.size()) < workers && next < jobs.size()) {
      std::vector<std::string> job_argv = argv;
      const std::size_t job = order[next++];
      job_argv.insert(job_argv.end(), {"--job", std::to_string(job)});
      running.push_back({job, std::make_unique<ChildProcess>("sweep --job", job_argv), clock::now() + timeout});
    }
    if (running.empty()) break;
    for (auto w = running.begin(); w != running.end();) {
      std::optional<std::string> how = w->child->ended();
      if (!how && clock::now() > w->deadline) {
        how = w->child->stop(std::chrono::milliseconds(0)) + " after " +
              (stopping ? std::string("the 30 s it had to stop") : "--job-timeout " + std::to_string(timeout.count()) + " s");
      }
      if (!how) {
        ++w;
        continue;
      }
      close_job(jobs, out_dir, w->job, *how);
      w = running.erase(w);
      if (tick) tick();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
}

}  // namespace stagger::coordinator
