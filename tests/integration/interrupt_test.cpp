// Issue 12, items 2, 3 and 6: an output folder is its run's; a signal ends a run cleanly (status "interrupted", summary.json, whole
// rows, modules stopped, no private folder left), the folders a SIGKILL left are removed by the next
// run, and a scene's name cannot steer the default output folder out of results/.
#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

bool alive(long pid) { return ::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH; }

std::size_t lines_of(const std::string& path) {
  std::ifstream in(path);
  std::size_t n = 0;
  for (std::string line; std::getline(in, line);) ++n;
  return n;
}

// Every row has the header's number of fields and the file ends with a newline.
void expect_whole_rows(const std::string& path) {
  const std::string text = slurp(path);
  ASSERT_FALSE(text.empty()) << path;
  EXPECT_EQ(text.back(), '\n') << path;
  std::istringstream in(text);
  std::string header;
  std::getline(in, header);
  const auto fields = std::count(header.begin(), header.end(), ',');
  for (std::string line; std::getline(in, line);) EXPECT_EQ(std::count(line.begin(), line.end(), ','), fields) << line;
}

// The /tmp/stagger-* folders whose owner file names `pid`.
int run_dirs_of(pid_t pid) {
  int count = 0;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator("/tmp", ec)) {
    if (entry.path().filename().string().rfind("stagger-", 0) != 0) continue;
    std::ifstream owner(entry.path() / "owner");
    long long p = 0;
    if (owner >> p && p == pid) ++count;
  }
  return count;
}

// Starts a long pendulum run into `out` (a child process) and returns once it is stepping (rows are
// flushed about every second); -1 if it did not start within 20 s.
pid_t start_long_run(const std::string& out) {
  const std::string coordinator = bin_path("coordinator"), scene = source_path("scenes/pendulum.pbtxt");
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::execl(coordinator.c_str(), coordinator.c_str(), "--scene", scene.c_str(), "--end-time", "10000", "--no-plot",
            "--out", out.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  const auto start = Clock::now();
  while (lines_of(out + "/trajectory.csv") < 3 && Clock::now() - start < std::chrono::seconds(20)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (lines_of(out + "/trajectory.csv") >= 3) return pid;
  if (pid > 0) {
    ::kill(pid, SIGKILL);
    ::waitpid(pid, nullptr, 0);
  }
  return -1;
}

TEST(Interrupt, SignalsEndTheRunCleanly) {
  for (const int signal : {SIGINT, SIGTERM, SIGHUP}) {
    const std::string name = signal == SIGINT ? "SIGINT" : signal == SIGTERM ? "SIGTERM" : "SIGHUP";
    const std::string out = fresh_dir("interrupt-" + name);
    const pid_t pid = start_long_run(out);
    ASSERT_GT(pid, 0) << name << ": the run did not start";
    const auto sent = Clock::now();
    ASSERT_EQ(::kill(pid, signal), 0);
    int status = 0;
    while (::waitpid(pid, &status, WNOHANG) == 0 && Clock::now() - sent < std::chrono::seconds(10)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    const double seconds = std::chrono::duration<double>(Clock::now() - sent).count();
    ASSERT_TRUE(WIFEXITED(status)) << name << ": did not exit within 10 s (or died of the signal)";
    EXPECT_EQ(WEXITSTATUS(status), 128 + signal) << name;
    EXPECT_LT(seconds, 3.0) << name;
    const Summary s(out + "/summary.json");
    EXPECT_EQ(s.text("status").rfind("interrupted: stopped by " + name + " after step ", 0), 0u) << s.text("status");
    EXPECT_GT(s.number("steps"), 0.0);
    expect_whole_rows(out + "/trajectory.csv");
    std::ifstream pids(out + "/pids");
    std::string role;
    long module_pid = 0;
    while (pids >> role >> module_pid) {
      if (role != "coordinator") {
        EXPECT_FALSE(alive(module_pid)) << name << ": " << role << " " << module_pid;
      }
    }
    EXPECT_EQ(run_dirs_of(pid), 0) << name << ": the private ipc folder stayed behind";
  }
}

// A folder of a coordinator that was SIGKILLed (its owner pid is gone) is removed by the next run.
TEST(Interrupt, NextRunRemovesFoldersOfKilledRuns) {
  const pid_t dead = ::fork();
  ASSERT_GE(dead, 0);
  if (dead == 0) ::_exit(0);
  int status = 0;
  ASSERT_EQ(::waitpid(dead, &status, 0), dead);
  char tmpl[] = "/tmp/stagger-XXXXXX";
  ASSERT_NE(::mkdtemp(tmpl), nullptr);
  const std::string stale = tmpl;
  std::ofstream(stale + "/owner") << dead << "\n";
  std::ofstream(stale + "/dynamics") << "";
  // Not a name mkdtemp makes: not a run folder, left alone (and not read: a test suite's thousands of
  // /tmp/stagger-test-* folders once cost every start 0.1 s).
  const std::string other = fresh_dir("owner-of-a-dead-pid");
  std::ofstream(other + "/owner") << dead << "\n";
  const std::string out = fresh_dir("interrupt-stale");
  const CommandResult r = run_coordinator("--end-time 0.1 --no-plot", out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_FALSE(fs::exists(stale)) << stale << " stayed";
  EXPECT_TRUE(fs::exists(other + "/owner")) << other << " was removed";
}

// The default output folder is results/<scene>-<method> with the name reduced to letters, digits,
// '-' and '_': a scene named "../../escape" writes to results/______escape-staggered.
TEST(Interrupt, SceneNameCannotLeaveResults) {
  const std::string dir = fresh_dir("interrupt-name");
  std::string text = slurp(source_path("scenes/pendulum.pbtxt"));
  const auto at = text.find("name: \"pendulum\"");
  ASSERT_NE(at, std::string::npos);
  text.replace(at, 16, "name: \"../../escape\"");
  std::ofstream(dir + "/named.pbtxt") << text;
  fs::create_directories(dir + "/a/b");
  const CommandResult r = run_command("sh -c 'cd " + dir + "/a/b && " + bin_path("coordinator") +
                                      " --scene ../../named.pbtxt --end-time 0.05 --no-plot'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir + "/a/b/results/______escape-staggered/summary.json")) << r.output;
  EXPECT_FALSE(fs::exists(dir + "/escape-staggered"));
  EXPECT_FALSE(fs::exists(dir + "/a/escape-staggered"));
}

// Issue 12 item 2: an output folder is its run's. A second coordinator on the folder of a running one
// is refused at once with the holder's pid and changes nothing there; a folder holding another
// scene's results is refused; the same scene's are replaced, and that is said.
TEST(OutputFolder, OneRunPerFolderAndNoSilentMix) {
  const std::string out = fresh_dir("outfolder");
  const std::string scene = source_path("scenes/pendulum.pbtxt");
  const pid_t pid = start_long_run(out);
  ASSERT_GT(pid, 0) << "the run did not start";
  const std::string scene_before = slurp(out + "/scene.pbtxt");
  const CommandResult second = run_coordinator("--end-time 0.1", out);  // the crank, into the pendulum's folder
  EXPECT_NE(second.exit_code, 0) << second.output;
  EXPECT_NE(second.output.find("in use by another run (coordinator pid " + std::to_string(pid) + ")"), std::string::npos)
      << second.output;
  EXPECT_EQ(slurp(out + "/scene.pbtxt"), scene_before);  // nothing of the second run was written
  ASSERT_EQ(::kill(pid, SIGTERM), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  EXPECT_EQ(Summary(out + "/summary.json").text("scene"), "pendulum");
  // The folder now holds the pendulum's results: the crank is refused, the pendulum replaces them.
  const CommandResult crank = run_coordinator("--end-time 0.1", out);
  EXPECT_NE(crank.exit_code, 0) << crank.output;
  EXPECT_NE(crank.output.find("holds the results of another scene (\"pendulum\", this one is \"slider_crank\")"),
            std::string::npos) << crank.output;
  EXPECT_EQ(Summary(out + "/summary.json").text("scene"), "pendulum");
  const CommandResult again = run_coordinator("--scene " + scene + " --end-time 0.1", out);
  EXPECT_EQ(again.exit_code, 0) << again.output;
  EXPECT_NE(again.output.find("replacing the results of an earlier run of 'pendulum' in " + out), std::string::npos)
      << again.output;
  EXPECT_EQ(Summary(out + "/summary.json").number("steps"), 10.0);
}

}  // namespace
}  // namespace stagger::test
