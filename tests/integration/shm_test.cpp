// Transport shm through the real processes: the same bits as direct on a scene with lock events,
// with and without the pass link, with rollbacks of rejected steps; a module killed or stopped
// while the other side waits on shared memory stops the run within the fault tests' bounds, naming
// it; and no segment is left in /dev/shm after any of the three processes is killed.
#include <gtest/gtest.h>

#include <dirent.h>
#include <signal.h>

#include <chrono>
#include <fstream>
#include <string>
#include <vector>

#include "test_support.hpp"

namespace stagger::test {
namespace {

using Clock = std::chrono::steady_clock;

const std::string kThreeLink = "--scene " + source_path("scenes/three_link_deploy_a.pbtxt") + " --end-time 1.5";
const std::string kPendulum = "--scene " + source_path("scenes/pendulum.pbtxt") + " --step 0.01 --end-time 10";

// Entries of /dev/shm that a coordinator of pid `pid` made ("stagger-<pid>-...").
std::vector<std::string> segments_of(long pid) {
  std::vector<std::string> found;
  const std::string prefix = "stagger-" + std::to_string(pid) + "-";
  DIR* dir = ::opendir("/dev/shm");
  if (!dir) return found;
  while (dirent* e = ::readdir(dir)) {
    if (std::string(e->d_name).rfind(prefix, 0) == 0) found.emplace_back(e->d_name);
  }
  ::closedir(dir);
  return found;
}

long coordinator_pid(const std::string& out) {
  std::ifstream in(out + "/pids");
  std::string role;
  long pid = 0;
  while (in >> role >> pid) {
    if (role == "coordinator") return pid;
  }
  return 0;
}

TEST(ShmTransport, BitIdenticalToDirectThroughEventsRollbacksAndWithoutThePassLink) {
  struct Case {
    std::string label, args;
  };
  const std::vector<Case> cases = {
      {"three-link A, locks", kThreeLink},
      {"three-link A, rtol 1e-5", kThreeLink + " --rtol 1e-5"},
      {"crank, every 7th step rejected", "--scene " + source_path("scenes/slider_crank.pbtxt") + " --end-time 1"},
  };
  for (const auto& c : cases) {
    std::string first;
    for (const std::string transport : {"direct", "shm --pass-link off", "shm"}) {
      const std::string out = fresh_dir("shm-bits");
      const std::string env = c.label.find("rejected") != std::string::npos ? "env STAGGER_REJECT_EVERY=7 " : "";
      const CommandResult r = run_command(env + bin_path("coordinator") + " --no-plot --out " + out + " --transport " +
                                          transport + " " + c.args);
      ASSERT_EQ(r.exit_code, 0) << c.label << ", " << transport << ": " << r.output;
      const std::string csv = slurp(out + "/trajectory.csv");
      ASSERT_GT(csv.size(), 1000u) << c.label;
      if (first.empty()) first = csv;
      EXPECT_EQ(csv, first) << c.label << ": " << transport << " differs from direct";
      EXPECT_TRUE(segments_of(coordinator_pid(out)).empty()) << c.label;
    }
  }
}

// Each fault while the other side waits on shared memory: named, within the bounds of
// Faults.ModuleFailuresStopTheRunCleanly, and /dev/shm clean afterwards.
TEST(ShmTransport, FaultsAreNamedAndLeaveNoSegment) {
  struct Case {
    const char* fault;
    const char* code;
    std::vector<std::string> expected;
    double seconds;
  };
  const std::vector<Case> cases = {
      {"dynamics:kill:50", "peer_failed", {"dynamics module (pid ", "killed by signal 9 (SIGKILL)", "step 50, t = 0.5 s"}, 2.0},
      {"constraint:kill:50", "peer_failed", {"constraint module (pid ", "killed by signal 9 (SIGKILL)", "step 50, t = 0.5 s"}, 2.0},
      {"constraint:exit:20", "peer_failed", {"constraint module (pid ", "exited with status 42", "step 20, t = 0.2 s"}, 2.0},
      {"dynamics:stop:50", "timeout", {"dynamics module (pid ", "step 50, t = 0.5 s"}, 3.5},
      {"constraint:stop:70", "timeout", {"constraint module (pid ", "did not answer Step within 2000 ms", "step 70, t = 0.7 s"}, 3.5},
  };
  for (const auto& c : cases) {
    const std::string out = fresh_dir(std::string("shm-fault-") + c.fault);
    const auto start = Clock::now();
    const CommandResult r = run_command(std::string("env STAGGER_FAULT_INJECT=") + c.fault + " " + bin_path("coordinator") +
                                        " --no-plot --timeout-ms 1000 --transport shm --out " + out + " " + kPendulum);
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    EXPECT_EQ(r.exit_code, 1) << c.fault << ": " << r.output;
    EXPECT_LT(seconds, c.seconds) << c.fault;
    const Summary s(out + "/summary.json");
    EXPECT_EQ(s.text("status").rfind(c.code, 0), 0u) << c.fault << ": " << s.text("status");
    EXPECT_EQ(s.text("transport"), "shm");
    for (const auto& want : c.expected) {
      EXPECT_NE(r.output.find(want), std::string::npos) << c.fault << ": expected '" << want << "' in " << r.output;
    }
    EXPECT_TRUE(segments_of(coordinator_pid(out)).empty()) << c.fault;
    // Steps go in batches of up to 64: every step before the failed one was delivered and written.
    const std::size_t failed_at = std::stoul(std::string(c.fault).substr(std::string(c.fault).rfind(':') + 1));
    EXPECT_EQ(s.number("steps"), static_cast<double>(failed_at - 1)) << c.fault;
    EXPECT_EQ(Csv(out + "/trajectory.csv").rows(), failed_at) << c.fault;
  }
  // The coordinator itself killed mid-run (SIGKILL: no destructor runs): its segments' names went
  // when both modules had mapped them, so nothing is left either.
  const std::string out = fresh_dir("shm-fault-coordinator");
  const CommandResult r = run_command("env STAGGER_FAULT_INJECT=coordinator:kill:300 " + bin_path("coordinator") +
                                      " --no-plot --transport shm --out " + out + " " + kPendulum);
  EXPECT_EQ(r.exit_code, 128 + SIGKILL) << r.output;
  const long pid = coordinator_pid(out);
  ASSERT_GT(pid, 0);
  EXPECT_TRUE(segments_of(pid).empty());
}

// The coordinator stops in the middle of a batch (--on-nonconverged fail at step 2 of steps 1..50):
// the same status and rows as over ipc, one step per request.
TEST(ShmTransport, StopInABatchKeepsTheRowsBefore) {
  const std::string starved = "--scene " + source_path("scenes/pendulum.pbtxt") +
                              " --end-time 0.5 --max-passes 2 --tol 1e-15 --on-nonconverged fail";
  std::string first;
  for (const char* transport : {"ipc", "shm"}) {
    const std::string out = fresh_dir(std::string("shm-stop-") + transport);
    const CommandResult r = run_coordinator(starved + " --transport " + transport, out);
    EXPECT_EQ(r.exit_code, 1) << r.output;
    const Summary s(out + "/summary.json");
    EXPECT_NE(s.text("status").find("(step 2, t = 0.02 s)"), std::string::npos) << transport << ": " << s.text("status");
    EXPECT_EQ(Csv(out + "/trajectory.csv").rows(), 2u) << transport;
    if (first.empty()) first = slurp(out + "/trajectory.csv");
    EXPECT_EQ(slurp(out + "/trajectory.csv"), first) << transport;
  }
}

// A batch ends at each checkpoint; a run killed mid-batch resumes over shm bit for bit.
TEST(ShmTransport, ResumeAfterAKillMidBatchIsBitIdentical) {
  const std::string args = "--scene " + source_path("scenes/three_link_deploy_a.pbtxt") + " --transport shm";
  const std::string ref = fresh_dir("shm-resume-ref"), cut = fresh_dir("shm-resume-cut");
  ASSERT_EQ(run_coordinator(args, ref).exit_code, 0);
  const CommandResult killed = run_command("env STAGGER_FAULT_INJECT=constraint:kill:110 " + bin_path("coordinator") +
                                           " --no-plot --checkpoint-every 25 --out " + cut + " " + args);
  ASSERT_EQ(killed.exit_code, 1) << killed.output;
  const CommandResult resumed = run_command(bin_path("coordinator") + " --no-plot --transport shm --resume " + cut);
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_EQ(slurp(cut + "/trajectory.csv"), slurp(ref + "/trajectory.csv"));
  EXPECT_EQ(Summary(cut + "/summary.json").text("transport"), "shm");
}

// Modules the user started (--bind), reached over shm: the same bits as launched ones; and when their
// coordinator is killed mid-run they end their session at once (its pid is in the segment), not after
// their idle timeout of 20 s.
TEST(ShmTransport, ConnectedModulesOverShmAndTheirCoordinatorKilled) {
  const std::string scene = source_path("scenes/pendulum.pbtxt");
  const std::string args = " --scene " + scene + " --step 0.01 --end-time 10 --transport shm";
  const std::string launched = fresh_dir("shm-connect-launched");
  ASSERT_EQ(run_coordinator(args, launched).exit_code, 0);
  for (const bool kill : {false, true}) {
    const std::string dir = fresh_dir(kill ? "shm-connect-kill" : "shm-connect");
    const std::string dyn_ep = "ipc://" + dir + "/dyn", con_ep = "ipc://" + dir + "/con";
    const std::string modules = bin_path("dynamics_module") + " --bind --idle-timeout-ms 20000 --scene " + scene +
                                " --endpoint " + dyn_ep + " & " + bin_path("constraint_module") +
                                " --bind --idle-timeout-ms 20000 --scene " + scene + " --endpoint " + con_ep + " & ";
    const std::string env = kill ? "env STAGGER_FAULT_INJECT=coordinator:kill:300 " : "";
    const auto start = Clock::now();
    const CommandResult r = run_command("sh -c '" + modules + env + bin_path("coordinator") + " --no-plot --out " + dir +
                                        "/run" + args + " --dynamics-endpoint " + dyn_ep + " --constraint-endpoint " +
                                        con_ep + "; rc=$?; wait; exit $rc'");
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    if (!kill) {
      ASSERT_EQ(r.exit_code, 0) << r.output;
      EXPECT_EQ(slurp(dir + "/run/trajectory.csv"), slurp(launched + "/trajectory.csv"));
    } else {
      EXPECT_EQ(r.exit_code, 128 + SIGKILL) << r.output;
      EXPECT_LT(seconds, 5.0) << "the modules waited for their idle timeout: " << r.output;  // `wait` for both modules
      EXPECT_TRUE(segments_of(coordinator_pid(dir + "/run")).empty());
    }
  }
}

}  // namespace
}  // namespace stagger::test
