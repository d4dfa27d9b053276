// Internal to the sweep executable: a sweep's jobs run by other processes. `sweep -j N` keeps N processes
// of `sweep --job K` running; `sweep --write-jobs DIR` writes the same commands for GNU parallel
// (DIR/jobs.txt) and a Slurm array (DIR/slurm.sh). Each job writes DIR/rows/<K>.csv; the merge
// (coordinator::merge_sweep_rows) rebuilds sweep.csv in the sequential sweep's order (docs/scaling.md).
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "coordinator/sweep.hpp"

namespace stagger::coordinator {

/// The command of every job of the sweep without its "--job K": this sweep executable (absolute) and the
/// options that make the grid, every path absolute, `--out out_dir`.
std::vector<std::string> sweep_job_argv(const SweepOptions& o, const std::string& out_dir);

/// argv as one shell command line (each word quoted where it needs to be).
std::string shell_line(const std::vector<std::string>& argv);

/// out_dir/jobs.txt (line K + 1: the command of job K) and, with `slurm`, out_dir/slurm.sh (an array
/// 0..jobs-1 running the same command with $SLURM_ARRAY_TASK_ID; without, an old one is removed). Throws Error(io)
/// naming the file.
void write_sweep_jobs(const std::string& out_dir, const std::vector<std::string>& argv, std::size_t jobs, bool slurm);

/// The number of jobs in out_dir/jobs.txt (its non-empty lines). Throws Error(io) naming the file.
std::size_t read_sweep_job_count(const std::string& out_dir);

/// Runs every job of `jobs` as a process `argv --job K`, at most `workers` at a time, the costliest first
/// (SweepJobs::cost; the rows' order is the merge's, not this).
/// A process that ends without its row file, or runs past `timeout` (then killed), gets a row with its
/// status (SweepJobs::describe). At a signal (interrupt_signal) no job starts and the running ones get
/// SIGINT: they end their runs as interrupted and write those rows; any still running 30 s later is killed.
/// `tick` is called after every job.
void run_sweep_parallel(const SweepJobs& jobs, const std::string& out_dir, const std::vector<std::string>& argv,
                        int workers, std::chrono::seconds timeout, const std::function<void()>& tick);

}  // namespace stagger::coordinator
