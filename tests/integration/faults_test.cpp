// Faults: a module killed, stopped, exiting or answering garbage at a given step, and the
// coordinator killed. Injected deterministically with STAGGER_FAULT_INJECT="role:action:step"
// (proto/include/stagger/fault.hpp), so no test sleeps to line up with a run. Every fault must
// stop the run within 2 s of its cause, name the module, its pid and what happened, the step and
// t, keep every committed step readable in trajectory.csv, and leave no process behind.
#include <gtest/gtest.h>

#include <dirent.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <fstream>
#include <sstream>
#include <thread>

#include "test_support.hpp"

namespace stagger::test {
namespace {

using Clock = std::chrono::steady_clock;

const std::string kPendulum = "--scene " + source_path("scenes/pendulum.pbtxt") + " --step 0.01 --end-time 10";

// True while a process exists and is not a zombie.
bool alive(long pid) {
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  if (!stat) return false;
  std::string line;
  std::getline(stat, line);
  const auto close = line.rfind(')');
  return close != std::string::npos && close + 2 < line.size() && line[close + 2] != 'Z';
}

// Live processes whose command line mentions `needle` (the run's unique output directory).
int processes_mentioning(const std::string& needle) {
  int count = 0;
  DIR* proc = ::opendir("/proc");
  while (dirent* e = ::readdir(proc)) {
    const long pid = std::strtol(e->d_name, nullptr, 10);
    if (pid <= 0 || pid == ::getpid()) continue;
    std::ifstream cmd(std::string("/proc/") + e->d_name + "/cmdline");
    std::string text((std::istreambuf_iterator<char>(cmd)), std::istreambuf_iterator<char>());
    if (text.find(needle) != std::string::npos && alive(pid)) ++count;
  }
  ::closedir(proc);
  return count;
}

std::map<std::string, long> pids(const std::string& out) {
  std::map<std::string, long> p;
  std::ifstream in(out + "/pids");
  std::string role;
  long pid = 0;
  while (in >> role >> pid) p[role] = pid;
  return p;
}

// Every line of the trajectory has the header's number of fields: no half-written row.
void expect_whole_rows(const std::string& path, std::size_t expected_rows) {
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  const auto fields = std::count(line.begin(), line.end(), ',');
  std::size_t rows = 0;
  while (std::getline(in, line)) {
    ++rows;
    EXPECT_EQ(std::count(line.begin(), line.end(), ','), fields) << "row " << rows << ": " << line;
  }
  EXPECT_EQ(rows, expected_rows);
}

struct FaultCase {
  const char* fault;
  const char* code;
  std::vector<std::string> expected;  // in both modes
  std::string on_link, off_link;      // only with the pass link on / off
  std::size_t rows;                   // committed steps 0 .. step-1
};

// Each fault, with the passes on the pass link (the default) and through the coordinator.
TEST(Faults, ModuleFailuresStopTheRunCleanly) {
  const std::vector<FaultCase> cases = {
      {"dynamics:kill:50", "peer_failed", {"dynamics module (pid ", "killed by signal 9 (SIGKILL)", "step 50, t = 0.5 s"}, "", "", 50},
      {"constraint:kill:50", "peer_failed", {"constraint module (pid ", "killed by signal 9 (SIGKILL)", "step 50, t = 0.5 s"}, "", "", 50},
      {"constraint:exit:20", "peer_failed", {"constraint module (pid ", "exited with status 42", "step 20, t = 0.2 s"}, "", "", 20},
      // On the pass link step 50 begins with the Apply that adopts its speculated predictor (no Predict).
      {"dynamics:stop:50", "timeout", {"dynamics module (pid ", "within 1000 ms", "step 50, t = 0.5 s"},
       "did not answer Apply within 1000 ms on the pass link", "did not answer Predict within 1000 ms", 50},
      {"constraint:stop:70", "timeout", {"constraint module (pid ", "step 70, t = 0.7 s"},
       "did not answer Step within 2000 ms", "did not answer Pass within 1000 ms", 70},
      {"dynamics:garbage:30", "bad_message", {"dynamics module (pid ", "does not parse as stagger.wire.Reply", "step 30"}, "", "", 30},
      {"constraint:garbage:40", "bad_message", {"constraint module (pid ", "does not parse", "step 40"}, "", "", 40},
  };
  for (const char* link : {"on", "off"}) {
    for (const auto& c : cases) {
      const std::string label = std::string(c.fault) + " (pass link " + link + ")";
      const std::string out = fresh_dir(std::string("fault-") + c.fault + "-" + link);
      const auto start = Clock::now();
      const CommandResult r = run_command(std::string("env STAGGER_FAULT_INJECT=") + c.fault + " " + bin_path("coordinator") +
                                          " --no-plot --timeout-ms 1000 --pass-link " + link + " --out " + out + " " + kPendulum);
      const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
      EXPECT_EQ(r.exit_code, 1) << label << ": " << r.output;
      // Stops within 2 s of the fault, plus the receive timeout for a stopped module (2 x 1 s for a
      // whole step on the pass link).
      EXPECT_LT(seconds, std::string(c.fault).find("stop") != std::string::npos ? 3.5 : 2.0) << label;
      const Summary s(out + "/summary.json");
      EXPECT_EQ(s.text("status").rfind(c.code, 0), 0u) << label << ": " << s.text("status");
      std::vector<std::string> expected = c.expected;
      const std::string& extra = std::string(link) == "on" ? c.on_link : c.off_link;
      if (!extra.empty()) expected.push_back(extra);
      for (const auto& want : expected) {
        EXPECT_NE(r.output.find(want), std::string::npos) << label << ": expected '" << want << "' in " << r.output;
      }
      EXPECT_EQ(s.number("steps"), static_cast<double>(c.rows - 1)) << label;
      expect_whole_rows(out + "/trajectory.csv", c.rows);
      // Both modules are gone: the failed one and the survivor, which the coordinator stops.
      for (const auto& [role, pid] : pids(out)) EXPECT_FALSE(alive(pid)) << label << ": " << role << " " << pid;
      EXPECT_EQ(processes_mentioning(out), 0) << label;
    }
  }
}

// The coordinator killed mid-run: both modules notice (PR_SET_PDEATHSIG) and are gone within 2 s;
// the rows written so far are whole.
TEST(Faults, CoordinatorKilledTakesItsModulesAlong) {
  const std::string out = fresh_dir("fault-coordinator");
  const CommandResult r = run_command("env STAGGER_FAULT_INJECT=coordinator:kill:300 " + bin_path("coordinator") +
                                      " --no-plot --out " + out + " " + kPendulum);
  EXPECT_EQ(r.exit_code, 128 + SIGKILL) << r.output;
  const auto p = pids(out);
  ASSERT_EQ(p.size(), 3u);
  const auto deadline = Clock::now() + std::chrono::seconds(2);
  while ((alive(p.at("dynamics")) || alive(p.at("constraint"))) && Clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));  // polling a bounded deadline, not synchronising
  }
  EXPECT_FALSE(alive(p.at("dynamics")));
  EXPECT_FALSE(alive(p.at("constraint")));
  EXPECT_EQ(processes_mentioning(out), 0);
  // No summary (the coordinator died), but the trajectory has whole rows only (flushed every 0.1 s).
  std::ifstream in(out + "/trajectory.csv");
  std::string header, line;
  std::getline(in, header);
  const auto fields = std::count(header.begin(), header.end(), ',');
  int rows = 0;
  while (std::getline(in, line)) {
    ++rows;
    EXPECT_EQ(std::count(line.begin(), line.end(), ','), fields) << line;
  }
  // Killed at the start of step 300: at most the rows of steps 0..299 (all of them when the last flush
  // came after step 299, which a loaded machine makes likely), never one of a later step.
  EXPECT_LE(rows, 300);
  EXPECT_GT(rows, 0);
}

}  // namespace
}  // namespace stagger::test

namespace stagger::test {
namespace {

// Checkpoints: a module killed mid-run, the run resumed from its last checkpoint, and the
// trajectory is bit-identical to the uninterrupted run's; so are the summary's figures. Through
// lock events and projections (three-link A, staggered-projected) and through Baumgarte's integral.
TEST(Faults, ResumeAfterAKillIsBitIdentical) {
  struct Case {
    std::string name, args, fault;
  };
  const std::vector<Case> cases = {
      {"three-link", "--scene " + source_path("scenes/three_link_deploy_a.pbtxt") + " --constraint-solver staggered-projected",
       "constraint:kill:110"},
      {"pendulum-baumgarte", "--scene " + source_path("scenes/pendulum.pbtxt") + " --end-time 3 --constraint-solver baumgarte --tol 1e-8",
       "dynamics:kill:170"},
  };
  for (const auto& c : cases) {
    const std::string ref = fresh_dir("resume-ref-" + c.name), cut = fresh_dir("resume-cut-" + c.name);
    ASSERT_EQ(run_coordinator(c.args, ref).exit_code, 0);
    const CommandResult killed =
        run_command("env STAGGER_FAULT_INJECT=" + c.fault + " " + bin_path("coordinator") + " --no-plot --checkpoint-every 25 --out " +
                    cut + " " + c.args);
    ASSERT_EQ(killed.exit_code, 1) << killed.output;
    EXPECT_NE(killed.output.find("killed by signal 9"), std::string::npos) << killed.output;
    const CommandResult resumed = run_command(bin_path("coordinator") + " --no-plot --resume " + cut);
    ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
    EXPECT_EQ(slurp(cut + "/trajectory.csv"), slurp(ref + "/trajectory.csv")) << c.name;
    const Summary a(ref + "/summary.json"), b(cut + "/summary.json");
    for (const char* key : {"steps", "passes_mean", "passes_max", "max_constraint_violation", "max_cond_s",
                            "projection_iterations_mean", "nonconverged_steps"}) {
      EXPECT_EQ(a.number(key), b.number(key)) << c.name << " " << key;
    }
  }
}

// Resuming a directory without a checkpoint is refused with a clear error.
TEST(Faults, ResumeWithoutCheckpointRefused) {
  const std::string out = fresh_dir("resume-none");
  ASSERT_EQ(run_coordinator("--scene " + source_path("scenes/pendulum.pbtxt") + " --end-time 0.1", out).exit_code, 0);
  const CommandResult r = run_command(bin_path("coordinator") + " --no-plot --resume " + out);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("checkpoint.pb: missing or unreadable"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace stagger::test

namespace stagger::test {
namespace {

// Record and replay: every exchange of a run (three-link A with locks and projections) is recorded;
// each module, replayed alone against the recording, reproduces its replies bit for bit. A module
// that behaves differently (here: built from another scene) is caught at the first difference.
TEST(Faults, RecordAndReplayBitForBit) {
  const std::string out = fresh_dir("record");
  const CommandResult run = run_coordinator("--scene " + source_path("scenes/three_link_deploy_a.pbtxt") +
                                                " --constraint-solver staggered-projected --record",
                                            out);
  ASSERT_EQ(run.exit_code, 0) << run.output;
  for (const char* module : {"dynamics", "constraint"}) {
    const CommandResult r = run_command(bin_path(std::string(module) + "_module") + " --scene " + out + "/scene.pbtxt --replay " +
                                        out + "/messages.rec");
    EXPECT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find(std::string("messages of the ") + module + " module reproduced bit for bit"), std::string::npos)
        << r.output;
  }
  std::string other = slurp(out + "/scene.pbtxt");
  other.replace(other.find("mass: 1"), 7, "mass: 2");
  std::ofstream(out + "/other.pbtxt") << other;
  const CommandResult bad = run_command(bin_path("constraint_module") + " --scene " + out + "/other.pbtxt --replay " + out +
                                        "/messages.rec");
  EXPECT_EQ(bad.exit_code, 1) << bad.output;
  EXPECT_NE(bad.output.find("message 1 of the constraint module"), std::string::npos) << bad.output;
  EXPECT_NE(bad.output.find("differs"), std::string::npos) << bad.output;
}

}  // namespace
}  // namespace stagger::test
