// sweep -j N, sweep --write-jobs DIR (GNU parallel, Slurm) and sweep --merge DIR (coordinator/src/sweep_parallel.cpp,
// docs/scaling.md): the jobs of a sweep run by other processes give the rows of the sequential sweep, in its order.
// In-process runs are deterministic: every column but the wall times is the same text.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

namespace fs = std::filesystem;

// Six jobs: three steps, two repetitions, 2 s of the pendulum.
std::string grid() {
  return " --scene " + source_path("scenes/pendulum.pbtxt") + " --reference-dir " + source_path("tests/reference") +
         " --step 0.01,0.005,0.002 --repeat 2 --end-time 2 --no-report";
}

std::vector<std::string> lines(const std::string& path) {
  std::vector<std::string> out;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) out.push_back(line);
  }
  return out;
}

std::vector<std::string> cells(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  for (std::string cell; std::getline(ss, cell, ',');) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

// sweep.csv's lines without the columns that are wall times (they differ from run to run).
std::vector<std::string> rows_without_times(const std::string& path) {
  const std::vector<std::string> all = lines(path);
  if (all.empty()) return {};
  const std::vector<std::string> names = cells(all.front());
  std::vector<std::string> out;
  for (const std::string& line : all) {
    const std::vector<std::string> c = cells(line);
    EXPECT_EQ(c.size(), names.size()) << path << ": " << line;
    std::string kept;
    for (std::size_t i = 0; i < c.size() && i < names.size(); ++i) {
      if (names[i] != "wall_time_s" && names[i] != "us_per_step") kept += c[i] + ",";
    }
    out.push_back(kept);
  }
  return out;
}

// The sequential sweep's sweep.csv (the reference of every test here), with its checks.
std::string sequential(const std::string& dir) {
  const CommandResult r = run_command(bin_path("sweep") + grid() + " --out " + dir);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  const Csv csv(dir + "/sweep.csv");
  EXPECT_EQ(csv.rows(), 6u);
  const double steps[] = {200, 400, 1000};
  for (std::size_t k = 0; k < csv.rows(); ++k) {
    EXPECT_EQ(csv.at(k, "steps"), steps[k % 3]) << "row " << k;
    EXPECT_EQ(csv.at(k, "repeat"), static_cast<double>(k / 3)) << "row " << k;
    EXPECT_GT(csv.at(k, "trajectory_error_max"), 0.0) << "row " << k;
  }
  // A smaller h, a smaller error (the first order of the staggered step): the rows are real runs.
  EXPECT_LT(csv.at(2, "trajectory_error_max"), csv.at(0, "trajectory_error_max") / 2);
  return dir + "/sweep.csv";
}

TEST(SweepParallel, TwoProcessesGiveTheSequentialRows) {
  const std::string dir = fresh_dir("sweep-j");
  const std::string reference = sequential(dir + "/j1");
  const CommandResult r = run_command(bin_path("sweep") + grid() + " -j 2 --out " + dir + "/j2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::vector<std::string> expected = rows_without_times(reference), got = rows_without_times(dir + "/j2/sweep.csv");
  ASSERT_EQ(got.size(), 7u);  // the header and six rows, in the sequential order
  EXPECT_EQ(got, expected);
  for (int k = 0; k < 6; ++k) {
    EXPECT_TRUE(fs::exists(dir + "/j2/runs/" + std::to_string(k) + "/trajectory.csv")) << "job " << k;
    EXPECT_TRUE(fs::exists(dir + "/j2/rows/" + std::to_string(k) + ".csv")) << "job " << k;
  }
  EXPECT_EQ(lines(dir + "/j2/jobs.txt").size(), 6u);
  fs::remove_all(dir);
}

// The peers' rows are jobs like the grid's: with -j 2 the Simbody rows (simbody_peer) come out in their places.
TEST(SweepParallel, ThePeersRowsAreJobsToo) {
  if (!fs::exists(bin_path("simbody_peer"))) GTEST_SKIP() << "simbody_peer is not built (libsimbody-dev absent)";
  const std::string dir = fresh_dir("sweep-j-simbody");
  const std::string sweep = bin_path("sweep") + " --scene " + source_path("scenes/heavy_top.pbtxt") + " --reference-dir " +
                            source_path("tests/reference") +
                            " --step 0.001 --simbody-accuracy 1e-4,1e-6 --end-time 1 --repeat 2 --no-report";
  const CommandResult one = run_command(sweep + " --out " + dir + "/j1");
  ASSERT_EQ(one.exit_code, 0) << one.output;
  const CommandResult two = run_command(sweep + " -j 2 --out " + dir + "/j2");
  ASSERT_EQ(two.exit_code, 0) << two.output;
  const std::vector<std::string> got = rows_without_times(dir + "/j2/sweep.csv");
  ASSERT_EQ(got.size(), 7u);  // per repetition: Stagger's row, then Simbody's two
  EXPECT_EQ(got, rows_without_times(dir + "/j1/sweep.csv"));
  const Csv csv(dir + "/j2/sweep.csv");
  const std::vector<std::string> lines_j2 = lines(dir + "/j2/sweep.csv");
  for (std::size_t k = 0; k < 6; ++k) {
    EXPECT_EQ(cells(lines_j2[k + 1]).at(1), k % 3 == 0 ? "staggered" : "simbody") << lines_j2[k + 1];
    EXPECT_GT(csv.at(k, "trajectory_error_max"), 0.0) << lines_j2[k + 1];
  }
  EXPECT_EQ(csv.at(1, "rtol"), 1e-4);
  EXPECT_EQ(csv.at(2, "rtol"), 1e-6);
  EXPECT_LT(csv.at(2, "trajectory_error_max"), csv.at(1, "trajectory_error_max"));
  fs::remove_all(dir);
}

TEST(SweepParallel, GnuParallelRunsTheJobsAndTheMergeRebuildsSweepCsv) {
  if (::access("/usr/bin/parallel", X_OK) != 0) {
    GTEST_SKIP() << "GNU parallel is not installed (/usr/bin/parallel; Debian: apt-get install parallel, or bash scripts/setup.sh)";
  }
  const std::string dir = fresh_dir("sweep-gnu-parallel");
  const std::string reference = sequential(dir + "/seq");
  const std::string jobs = dir + "/jobs";
  const CommandResult w = run_command(bin_path("sweep") + grid() + " --write-jobs " + jobs);
  ASSERT_EQ(w.exit_code, 0) << w.output;
  const std::vector<std::string> list = lines(jobs + "/jobs.txt");
  ASSERT_EQ(list.size(), 6u);
  EXPECT_NE(list[5].find(" --job 5"), std::string::npos) << list[5];
  EXPECT_NE(list[5].find(" --out " + jobs), std::string::npos) << list[5];
  EXPECT_FALSE(fs::exists(jobs + "/sweep.csv")) << "--write-jobs ran the sweep";
  const std::string slurm = slurp(jobs + "/slurm.sh");
  EXPECT_NE(slurm.find("#SBATCH --array=0-5\n"), std::string::npos) << slurm;
  EXPECT_NE(slurm.find("--job \"$SLURM_ARRAY_TASK_ID\""), std::string::npos) << slurm;

  // Run from another folder: every path in the jobs is absolute.
  const CommandResult p = run_command("bash -c 'cd / && /usr/bin/parallel --will-cite -j 2 :::: " + jobs + "/jobs.txt'");
  ASSERT_EQ(p.exit_code, 0) << p.output;
  const CommandResult m = run_command(bin_path("sweep") + " --merge " + jobs);
  ASSERT_EQ(m.exit_code, 0) << m.output;
  EXPECT_EQ(rows_without_times(jobs + "/sweep.csv"), rows_without_times(reference));
  EXPECT_TRUE(fs::exists(jobs + "/report.html")) << m.output;
  fs::remove_all(dir);
}

TEST(SweepParallel, TheMergeOfAJobsDirectoryReproducesSweepCsvAndNamesAMissingRow) {
  const std::string dir = fresh_dir("sweep-merge");
  const std::string reference = sequential(dir + "/out");
  const std::string original = slurp(reference);
  fs::remove(reference);
  const CommandResult m = run_command(bin_path("sweep") + " --merge " + dir + "/out --no-report");
  ASSERT_EQ(m.exit_code, 0) << m.output;
  EXPECT_EQ(slurp(reference), original);  // byte for byte, the wall times too: the rows as the jobs wrote them

  fs::remove(dir + "/out/rows/4.csv");
  const CommandResult missing = run_command(bin_path("sweep") + " --merge " + dir + "/out --no-report");
  EXPECT_EQ(missing.exit_code, 1) << missing.output;
  EXPECT_NE(missing.output.find("1 of 6 jobs wrote no row"), std::string::npos) << missing.output;
  EXPECT_NE(missing.output.find("not in sweep.csv: 4 "), std::string::npos) << missing.output;
  std::vector<std::string> expected = lines(dir + "/out/rows/0.csv");  // the header and job 0's row
  for (int k : {1, 2, 3, 5}) expected.push_back(lines(dir + "/out/rows/" + std::to_string(k) + ".csv").at(1));
  EXPECT_EQ(lines(reference), expected);

  const CommandResult with_grid = run_command(bin_path("sweep") + " --merge " + dir + "/out --step 0.1");
  EXPECT_EQ(with_grid.exit_code, 2) << with_grid.output;
  EXPECT_NE(with_grid.output.find("--step cannot go with it"), std::string::npos) << with_grid.output;
  const CommandResult no_jobs = run_command(bin_path("sweep") + " --merge " + dir + "/nothing-here");
  EXPECT_EQ(no_jobs.exit_code, 2) << no_jobs.output;
  EXPECT_NE(no_jobs.output.find(dir + "/nothing-here/jobs.txt: cannot be read"), std::string::npos) << no_jobs.output;
  fs::remove_all(dir);
}

TEST(SweepParallel, AJobIndexOutOfRangeIsRefused) {
  const std::string dir = fresh_dir("sweep-job-range");
  const CommandResult last = run_command(bin_path("sweep") + grid() + " --job 5 --out " + dir);
  ASSERT_EQ(last.exit_code, 0) << last.output;
  const Csv row(dir + "/rows/5.csv");  // job 5: repetition 1, h = 0.002
  ASSERT_EQ(row.rows(), 1u);
  EXPECT_EQ(row.at(0, "repeat"), 1.0);
  EXPECT_EQ(row.at(0, "h"), 0.002);
  EXPECT_EQ(row.at(0, "steps"), 1000.0);
  const CommandResult past = run_command(bin_path("sweep") + grid() + " --job 6 --out " + dir);
  EXPECT_EQ(past.exit_code, 2) << past.output;
  EXPECT_NE(past.output.find("--job 6: out of range: this sweep has 6 jobs, 0 to 5 (--repeat 2 x 3 runs)"), std::string::npos)
      << past.output;
  EXPECT_FALSE(fs::exists(dir + "/rows/6.csv"));
  fs::remove_all(dir);
}

// A job that runs past --job-timeout is killed and its row says so; the others' rows stand. Job 1 takes 10^7
// steps (seconds on any machine), job 0 and job 2 10^3 and 2 x 10^3 (well inside the 2 s under the sanitizers,
// where 2 x 10^4 steps once took longer than the 1 s this test had).
TEST(SweepParallel, AJobPastItsTimeoutIsKilledAndItsRowSaysSo) {
  const std::string dir = fresh_dir("sweep-job-timeout");
  const CommandResult r = run_command(bin_path("sweep") + " --scene " + source_path("scenes/pendulum.pbtxt") +
                                      " --step 0.05,0.000005,0.025 --end-time 50 --repeat 1 --no-report -j 2 --job-timeout 2 --out " + dir);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  const std::vector<std::string> got = lines(dir + "/sweep.csv");
  ASSERT_EQ(got.size(), 4u) << r.output;
  EXPECT_EQ(cells(got[1]).at(12), "ok");
  EXPECT_EQ(cells(got[2]).at(12), "failed: sweep --job 1 killed by signal 9 (SIGKILL) after --job-timeout 2 s and wrote no row "
                                  "(its message is on stderr)");
  EXPECT_EQ(cells(got[2]).at(5), "5e-06");  // the row of job 1 has its configuration
  EXPECT_EQ(cells(got[3]).at(12), "ok");
  EXPECT_EQ(cells(got[3]).at(13), "2000");
  fs::remove_all(dir);
}

// SIGINT to `sweep -j 2` while it runs jobs 1 and 2 (the two long ones, started first): they end as interrupted
// and write their rows, jobs 0 and 3 never start; sweep.csv has the rows so far and the exit status is 128 + SIGINT.
TEST(SweepParallel, AnInterruptStopsTheWorkersAndKeepsTheRowsSoFar) {
  const std::string dir = fresh_dir("sweep-j-interrupt");
  const std::string sweep = bin_path("sweep") + " --scene " + source_path("scenes/pendulum.pbtxt") +
                            " --step 0.05,0.00004,0.00005,0.04 --end-time 400 --repeat 1 --no-report -j 2 --out " + dir;
  // Wait (at most 30 s) until both workers have begun their runs (runs/1 and runs/2), then interrupt the parent.
  const std::string script = sweep + " & p=$!; for i in $(seq 600); do [ -d " + dir + "/runs/1 ] && [ -d " + dir +
                             "/runs/2 ] && break; sleep 0.05; done; sleep 0.2; kill -INT $p; wait $p; echo \"exit=$?\"";
  const CommandResult r = run_command("bash -c '" + script + "'");
  EXPECT_NE(r.output.find("exit=130"), std::string::npos) << r.output;
  const std::vector<std::string> got = lines(dir + "/sweep.csv");
  ASSERT_EQ(got.size(), 3u) << r.output;
  EXPECT_EQ(cells(got[1]).at(5), "4e-05");
  EXPECT_EQ(cells(got[2]).at(5), "5e-05");
  for (int k : {1, 2}) EXPECT_EQ(cells(got[k]).at(12).rfind("interrupted: stopped by SIGINT after step", 0), 0u) << got[k];
  for (int k : {1, 2}) EXPECT_GT(std::stod(cells(got[k]).at(13)), 0.0) << "steps before the interrupt: " << got[k];
  EXPECT_NE(r.output.find("2 of 4 jobs wrote no row"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("not in sweep.csv: 0, 3 "), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir + "/rows/0.csv"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace stagger::test
