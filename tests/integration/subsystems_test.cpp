// Issue 14, subsystems: a scene's bodies integrated by several dynamics module processes (one per
// subsystem, each with its own M and Q only), the constraint module holding every row, the coordinator
// sending each pass to every dynamics module before it reads any reply (docs/scaling.md "Subsystems").
// Through the real coordinator and its K + 1 module processes over real local sockets.
//
// Same answer: M is block diagonal by bodies, so the split changes no arithmetic of the one-module run
// (each module computes its bodies' M^-1 Q and its part of a = M^-1 (Q - f) exactly as the whole
// scene's module does; the constraint module's S = B M^-1 B^T is unchanged): the trajectories must be
// the same bit for bit (the CSV prints every double with 17 digits), over every transport.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <cmath>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

const std::string kCrankScene = source_path("scenes/slider_crank_subsystems.pbtxt");
const std::string kCrank = "--scene " + kCrankScene + " --reference " + source_path("tests/reference/ref_slider_crank.csv");

// The scene's two subsystems (crank, rod) over each transport, and --subsystems 1 (one module for the
// whole scene, the pass link on where the transport has one): one trajectory.
TEST(Subsystems, CrankInTwoSubsystemsIsTheOneModuleRunBitForBit) {
  const std::string whole = fresh_dir("sub-crank-whole");
  const CommandResult one = run_coordinator(kCrank + " --subsystems 1 --transport ipc", whole);
  ASSERT_EQ(one.exit_code, 0) << one.output;
  const std::string expected = slurp(whole + "/trajectory.csv");
  ASSERT_GT(expected.size(), 10000u);
  const Summary s1(whole + "/summary.json");
  EXPECT_EQ(s1.raw("subsystems"), "[]");
  for (const char* transport : {"ipc", "shm", "tcp", "inproc", "direct"}) {
    const std::string out = fresh_dir(std::string("sub-crank-") + transport);
    const CommandResult r = run_coordinator(kCrank + " --transport " + transport, out);
    ASSERT_EQ(r.exit_code, 0) << transport << ": " << r.output;
    const Summary s(out + "/summary.json");
    EXPECT_EQ(s.text("status"), "ok");
    EXPECT_EQ(s.raw("subsystems"), "[\"crank\", \"rod\"]");
    EXPECT_EQ(s.text("pass_link"), "false");  // the coordinator carries each pass to both modules
    EXPECT_EQ(slurp(out + "/trajectory.csv"), expected) << transport << " in two subsystems differs from one module";
    // The same accuracy against the reference, of course (the paper's h = 0.01: 2.3e-2 rad at most).
    EXPECT_EQ(s.number("trajectory_error_max"), s1.number("trajectory_error_max"));
    EXPECT_LE(s.number("trajectory_error_max"), 0.025);
  }
}

// Three processes become four: two dynamics modules (their own pids, in summary.json and OUT/pids) and the
// constraint module; the messages are the protocol's: per pass Pass and an Apply to each dynamics module,
// per step a Predict to each and ConCommit; Hello and Init to every module, the last Commit to each dynamics
// module, Shutdown to every module.
TEST(Subsystems, EachSubsystemIsAProcessAndTheMessagesAreTheProtocols) {
  const std::string out = fresh_dir("sub-crank-messages");
  const CommandResult r = run_coordinator(kCrank + " --transport ipc --end-time 1", out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Summary s(out + "/summary.json");
  std::ifstream pids(out + "/pids");
  std::map<std::string, std::vector<long>> by_role;
  std::string role;
  long pid = 0;
  while (pids >> role >> pid) by_role[role].push_back(pid);
  ASSERT_EQ(by_role["dynamics"].size(), 2u);
  ASSERT_EQ(by_role["constraint"].size(), 1u);
  EXPECT_NE(by_role["dynamics"][0], by_role["dynamics"][1]);
  EXPECT_NE(by_role["dynamics"][0], by_role["constraint"][0]);
  EXPECT_NE(by_role["dynamics"][1], static_cast<long>(::getpid()));
  EXPECT_EQ(s.raw("subsystem_pids"),
            "[" + std::to_string(by_role["dynamics"][0]) + ", " + std::to_string(by_role["dynamics"][1]) + "]");
  const double k = 2, steps = s.number("steps"), passes = s.number("passes_mean") * steps;
  EXPECT_EQ(s.number("messages"), (2 + 2 * k) * passes + (2 * k + 2) * steps + 8 * k + 6)
      << "passes " << passes << ", steps " << steps;
}

// A generated chain split evenly (--subsystems K), fixed point, Newton, error-controlled steps and local
// extrapolation (each module restarted from its part of the combined state): the one-module trajectory, bit
// for bit. A spatial chain too (quaternions: 7 coordinates, 6 velocities a body).
TEST(Subsystems, ChainsSplitEvenlyGiveTheOneModuleTrajectory) {
  struct Case {
    const char* label;
    std::string args;
    std::vector<int> splits;
  };
  const std::vector<Case> cases = {
      {"chain", "--scene chain:30 --end-time 0.5", {2, 3, 7}},
      {"newton", "--scene chain:8 --end-time 0.05 --iteration newton", {2}},
      {"rtol", "--scene chain:10 --end-time 0.5 --rtol 1e-6", {3}},
      {"local-extrapolation", "--scene chain:10 --end-time 0.3 --rtol 1e-6 --extrapolate 2", {2}},
      {"chain3d", "--scene chain3d:9 --end-time 0.1", {3}},
  };
  for (const Case& c : cases) {
    const std::string whole = fresh_dir(std::string("sub-") + c.label + "-1");
    const CommandResult one = run_coordinator(c.args + " --transport direct", whole);
    ASSERT_EQ(one.exit_code, 0) << c.label << ": " << one.output;
    const std::string expected = slurp(whole + "/trajectory.csv");
    for (int k : c.splits) {
      const std::string out = fresh_dir(std::string("sub-") + c.label + "-" + std::to_string(k));
      const CommandResult r = run_coordinator(c.args + " --transport ipc --subsystems " + std::to_string(k), out);
      ASSERT_EQ(r.exit_code, 0) << c.label << " K = " << k << ": " << r.output;
      EXPECT_EQ(Summary(out + "/summary.json").raw("subsystem_pids").size() > 2, true);
      EXPECT_EQ(slurp(out + "/trajectory.csv"), expected) << c.label << " in " << k << " subsystems";
    }
  }
}

// A scene file of one's own with a subsystem error: file and line named, no module started.
std::string crank_with(const std::string& name, const std::string& from, const std::string& to) {
  std::string text = slurp(kCrankScene);
  const auto at = text.find(from);
  if (at == std::string::npos) throw std::runtime_error("not in the scene: " + from);
  text.replace(at, from.size(), to);
  const std::string path = fresh_dir("sub-bad-" + name) + "/" + name + ".pbtxt";
  std::ofstream(path) << text;
  return path;
}

int line_of(const std::string& path, const std::string& needle) {
  std::ifstream in(path);
  std::string line;
  for (int k = 1; std::getline(in, line); ++k) {
    if (line.find(needle) != std::string::npos) return k;
  }
  return -1;
}

TEST(Subsystems, BadSubsystemsAreRefusedNamingFileAndLine) {
  // One body names a subsystem, the other none.
  const std::string partial = crank_with("partial", "  subsystem: \"rod\"\n", "");
  {
    const std::string out = fresh_dir("sub-bad-partial-run");
    const CommandResult r = run_coordinator("--scene " + partial + " --end-time 0.1", out);
    EXPECT_EQ(r.exit_code, 2) << r.output;  // bad input
    EXPECT_NE(r.output.find("body 'rod' names no subsystem, other bodies do"), std::string::npos) << r.output;
    // The field is absent: the line of the body that lacks it.
    EXPECT_NE(r.output.find(partial + ":" + std::to_string(line_of(partial, "name: \"rod\"") - 1) + ":"), std::string::npos)
        << r.output;
  }
  // --subsystems K on a scene that names its own; more subsystems than bodies; shm not yet.
  const struct {
    std::string args, message;
  } flags[] = {
      {"--scene " + kCrankScene + " --subsystems 2", "splits a scene whose bodies name no subsystem; this one's do"},
      {"--scene chain:5 --subsystems 6", "--subsystems 6: the scene has only 5 bodies"},
      {"--scene " + kCrankScene + " --record", "not with --record yet"},
      {"--scene " + kCrankScene + " --dynamics-endpoint ipc:///tmp/x --constraint-endpoint ipc:///tmp/y",
       "--dynamics-endpoint: 1 endpoint(s) for 2 dynamics module(s) (the scene's subsystems, in order: one each)"},
  };
  for (const auto& f : flags) {
    const std::string out = fresh_dir("sub-bad-flag");
    const CommandResult r = run_coordinator(f.args + " --end-time 0.1", out);
    EXPECT_EQ(r.exit_code, 2) << f.args << ": " << r.output;
    EXPECT_NE(r.output.find(f.message), std::string::npos) << f.args << ": " << r.output;
  }
}

// A spring between the crank and the rod (a force between subsystems): the coordinator evaluates it at every
// pass point (M^-1 Q_if into the point's a_free and w, Q_if out of each module's f), so the split run is the
// one-module run to rounding: measured 1.3e-11 rad and rad/s at most over the scene's 10 s; the bound here,
// 1e-9. The spring matters: without it the trajectory differs by more than 1e-4.
TEST(Subsystems, AForceBetweenSubsystemsIsTheOneModuleRunToRounding) {
  std::string text = slurp(kCrankScene);
  text.replace(text.find("solver {"), 8, R"(forces {
  name: "coupling"
  spring { a { body: "crank" point: "pin" } b { body: "rod" point: "slider_end" } stiffness: 50 damping: 0.5 rest_length: 0.3 }
}
solver {)");
  const std::string dir = fresh_dir("sub-spring");
  const std::string scene = dir + "/spring.pbtxt";
  std::ofstream(scene) << text;
  const std::string split = dir + "/split", whole = dir + "/whole", free = dir + "/free";
  for (const auto& [out, args] : std::vector<std::pair<std::string, std::string>>{
           {split, "--scene " + scene + " --transport ipc"},
           {whole, "--scene " + scene + " --subsystems 1 --transport direct"},
           {free, "--scene " + kCrankScene + " --transport direct"}}) {
    const CommandResult r = run_coordinator(args, out);
    ASSERT_EQ(r.exit_code, 0) << args << ": " << r.output;
  }
  EXPECT_EQ(Summary(split + "/summary.json").text("status"), "ok");
  const Csv a(split + "/trajectory.csv"), b(whole + "/trajectory.csv"), c(free + "/trajectory.csv");
  ASSERT_EQ(a.rows(), b.rows());
  ASSERT_EQ(a.rows(), 1001u);
  double differs = 0.0, spring = 0.0;
  for (std::size_t i = 0; i < a.rows(); ++i) {
    for (const char* column : {"theta", "phi", "x", "y", "dtheta", "dphi", "dx", "dy"}) {
      differs = std::max(differs, std::abs(a.at(i, column) - b.at(i, column)));
      spring = std::max(spring, std::abs(a.at(i, column) - c.at(i, column)));
    }
  }
  EXPECT_LE(differs, 1e-9);
  EXPECT_GT(spring, 1e-4);
}

// Three-link A (METHOD.md's deployment benchmark) with each link a subsystem: its torsional springs are all
// between subsystems (the coordinator's), its three events remove them and lock the joints. The coordinator
// decides the events on the whole q and names them to each module (Predict.fired): the locks fire at the same
// steps as in the one-module run, the trajectory is that run's to rounding (measured 6.3e-11 in any column,
// lambda included; bound 1e-8), and its error against the reference is the same.
TEST(Subsystems, ThreeLinkAInThreeSubsystemsLocksAsOneModuleDoes) {
  const std::string scene = "--scene " + source_path("scenes/three_link_deploy_a.pbtxt") + " --reference " +
                            source_path("tests/reference/ref_three_link_deploy_a.csv");
  const std::string split = fresh_dir("sub-three-split"), whole = fresh_dir("sub-three-whole");
  const CommandResult r = run_coordinator(scene + " --subsystems 3 --transport ipc", split);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ASSERT_EQ(run_coordinator(scene + " --transport ipc", whole).exit_code, 0);
  const Summary s(split + "/summary.json"), s1(whole + "/summary.json");
  EXPECT_EQ(s.text("status"), "ok");
  EXPECT_EQ(s.raw("subsystems"), "[\"1\", \"2\", \"3\"]");
  EXPECT_NEAR(s.number("trajectory_error_max"), s1.number("trajectory_error_max"), 1e-9);
  const Csv a(split + "/trajectory.csv"), b(whole + "/trajectory.csv");
  ASSERT_EQ(a.rows(), b.rows());
  const std::string rows_a = slurp(split + "/trajectory.csv"), rows_b = slurp(whole + "/trajectory.csv");
  for (const char* event : {"joint_23_straight", "joint_12_straight", "wall_straight"}) {
    EXPECT_NE(rows_a.find(event), std::string::npos) << event;
  }
  double worst = 0.0;
  for (std::size_t i = 0; i < a.rows(); ++i) {
    EXPECT_EQ(a.at(i, "active_rows"), b.at(i, "active_rows")) << "row " << i;  // the locks at the same steps
    for (const char* column : {"x1", "y1", "th1", "x2", "y2", "th2", "x3", "y3", "th3", "lambda_lock_12"}) {
      if (a.has(column)) worst = std::max(worst, std::abs(a.at(i, column) - b.at(i, column)));
    }
  }
  EXPECT_LE(worst, 1e-8);
}

// A split run's checkpoint holds every subsystem module's state (Checkpoint.more_dynamics) and the run's
// --subsystems: killed after step 100 of three-link A in three subsystems (two locks fired by then, two interface
// springs removed), resumed with --resume alone: the uninterrupted run's trajectory, bit for bit.
TEST(Subsystems, AKilledSplitRunResumesFromItsCheckpointBitForBit) {
  const std::string args = "--scene " + source_path("scenes/three_link_deploy_a.pbtxt") +
                           " --subsystems 3 --checkpoint-every 50 --transport ipc";
  const std::string full = fresh_dir("sub-ck-full"), cut = fresh_dir("sub-ck-cut");
  ASSERT_EQ(run_coordinator(args, full).exit_code, 0);
  const CommandResult killed = run_command("env STAGGER_FAULT_INJECT=coordinator:kill:101 " + bin_path("coordinator") +
                                           " --no-plot --out " + cut + " " + args);
  EXPECT_EQ(killed.exit_code, 128 + SIGKILL) << killed.output;
  EXPECT_LT(Csv(cut + "/trajectory.csv").rows(), 150u);
  const CommandResult resumed = run_command(bin_path("coordinator") + " --no-plot --resume " + cut);
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_EQ(Summary(cut + "/summary.json").raw("subsystems"), "[\"1\", \"2\", \"3\"]");
  EXPECT_EQ(slurp(cut + "/trajectory.csv"), slurp(full + "/trajectory.csv"));
  // --subsystems cannot change on a resume.
  const CommandResult changed = run_command(bin_path("coordinator") + " --no-plot --resume " + cut + " --subsystems 1");
  EXPECT_NE(changed.exit_code, 0);
  EXPECT_NE(changed.output.find("--subsystems cannot be given with --resume"), std::string::npos) << changed.output;
}

// One subsystem's process killed mid-run: the run stops within a few seconds naming that module (its
// subsystem and pid), the rows committed so far stay readable, and no module process is left.
TEST(Subsystems, AKilledSubsystemModuleIsNamedAndTheRowsKept) {
  for (const char* transport : {"ipc", "shm"}) {
    const std::string out = fresh_dir(std::string("sub-kill-") + transport);
    const pid_t coordinator = spawn({bin_path("coordinator"), "--no-plot", "--no-report", "--out", out, "--scene", "chain:40",
                                     "--subsystems", "2", "--end-time", "1000", "--output-interval", "0.01", "--transport",
                                     transport},
                                    out + ".log");
    std::vector<long> dynamics;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < deadline) {
      std::ifstream pids(out + "/pids");
      std::string role;
      long pid = 0;
      dynamics.clear();
      while (pids >> role >> pid) {
        if (role == "dynamics") dynamics.push_back(pid);
      }
      const std::string rows = slurp(out + "/trajectory.csv");
      if (dynamics.size() == 2 && std::count(rows.begin(), rows.end(), '\n') > 20) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_EQ(dynamics.size(), 2u) << transport;
    const auto killed_at = std::chrono::steady_clock::now();
    ::kill(static_cast<pid_t>(dynamics[1]), SIGKILL);
    int status = 0;
    ASSERT_EQ(::waitpid(coordinator, &status, 0), coordinator);
    const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed_at).count();
    EXPECT_LE(took, 5.0) << transport;
    EXPECT_EQ(WEXITSTATUS(status), 1) << transport;
    const std::string log = slurp(out + ".log");
    EXPECT_NE(log.find("dynamics module of subsystem '2' (pid " + std::to_string(dynamics[1]) + ")"), std::string::npos)
        << transport << ": " << log;
    const Csv rows(out + "/trajectory.csv");
    EXPECT_GT(rows.rows(), 10u) << transport;
    EXPECT_NE(Summary(out + "/summary.json").text("status").find("subsystem '2'"), std::string::npos) << transport;
    for (long pid : dynamics) EXPECT_NE(::kill(static_cast<pid_t>(pid), 0), 0) << transport << ": pid " << pid << " lives";
    // No segment of this run left in /dev/shm (each subsystem module had one).
    const std::string prefix = "stagger-" + std::to_string(coordinator) + "-";
    for (const auto& entry : std::filesystem::directory_iterator("/dev/shm")) {
      EXPECT_NE(entry.path().filename().string().rfind(prefix, 0), 0u) << transport << ": left " << entry.path();
    }
  }
}

}  // namespace
}  // namespace stagger::test
