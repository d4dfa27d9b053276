// The three processes over real local sockets: transports give bit-identical results, the
// message count per pass is the protocol's, running modules can be connected to, and a peer
// that is not the expected one (another scene, a dead process) stops the run with a clear error.
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <sstream>

#include "test_support.hpp"

namespace stagger::test {
namespace {

const std::string kCrankOneSecond = "--scene " + source_path("scenes/slider_crank.pbtxt") +
                                    " --end-time 1 --step 0.01 --eps 1e-6 --tol 1e-10 --max-passes 10";

// direct (calls), inproc (threads), ipc, shm and tcp run the same code on the same messages: the trajectories
// must agree bit for bit (the CSV prints every double with 17 significant digits).
TEST(Transport, DirectInprocIpcShmTcpBitIdentical) {
  std::string first;
  for (const char* transport : {"direct", "inproc", "ipc", "shm", "tcp"}) {
    const std::string out = fresh_dir(std::string("bits-") + transport);
    const CommandResult r = run_coordinator(kCrankOneSecond + " --transport " + transport, out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_EQ(Summary(out + "/summary.json").text("transport"), transport);
    const std::string csv = slurp(out + "/trajectory.csv");
    ASSERT_GT(csv.size(), 1000u);
    if (first.empty()) first = csv;
    EXPECT_EQ(csv, first) << transport << " differs from direct";
  }
}

// The protocol's message count (docs/protocol.md). Through the coordinator (--pass-link off): per
// pass Pass + Apply (4 messages), per step Predict + ConCommit (4). On the pass link (the default):
// per pass one Apply (2), per step the Step (2): every step's predictor but the first's comes with the
// previous step's last Apply (the speculative predictor), the first step's Predict (2). Both: Hello and
// Init to each module (8), the last Commit (2) and Shutdown to each (4).
TEST(Transport, MessagesPerPassMatchProtocol) {
  for (const char* link : {"off", "on"}) {
    const std::string out = fresh_dir(std::string("messages-") + link);
    const CommandResult r = run_coordinator(kCrankOneSecond + " --transport ipc --pass-link " + link, out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const Summary s(out + "/summary.json");
    const double steps = s.number("steps");
    const double passes = s.number("passes_mean") * steps;
    const double per_pass = std::string(link) == "on" ? 2 : 4;
    EXPECT_EQ(s.text("pass_link"), std::string(link) == "on" ? "true" : "false");
    const double per_step = std::string(link) == "on" ? 2 * steps + 2 : 4 * steps;
    EXPECT_EQ(s.number("messages"), per_pass * passes + per_step + 14) << link << ": passes " << passes << ", steps " << steps;
  }
}

// The pass link and the coordinator's loop compute the same steps: identical trajectories.
TEST(Transport, PassLinkBitIdenticalToCoordinatorLoop) {
  std::string first;
  for (const char* link : {"off", "on"}) {
    const std::string out = fresh_dir(std::string("passlink-") + link);
    const CommandResult r = run_coordinator(kCrankOneSecond + " --transport tcp --pass-link " + link, out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const std::string csv = slurp(out + "/trajectory.csv");
    if (first.empty()) first = csv;
    EXPECT_EQ(csv, first) << "pass link " << link;
  }
}

// Modules started by the user (bound on private ipc endpoints), the coordinator connects to
// them: same results as when it launches them.
TEST(Transport, ConnectsToRunningModules) {
  const std::string dir = fresh_dir("connect");
  const std::string scene = source_path("scenes/slider_crank.pbtxt");
  const std::string dyn_ep = "ipc://" + dir + "/dyn", con_ep = "ipc://" + dir + "/con";
  const std::string modules = bin_path("dynamics_module") + " --bind --idle-timeout-ms 20000 --scene " + scene +
                              " --endpoint " + dyn_ep + " & " + bin_path("constraint_module") +
                              " --bind --idle-timeout-ms 20000 --scene " + scene + " --endpoint " + con_ep + " & ";
  const CommandResult r = run_command("sh -c '" + modules + bin_path("coordinator") + " --no-plot --out " + dir +
                                      "/run " + kCrankOneSecond + " --dynamics-endpoint " + dyn_ep +
                                      " --constraint-endpoint " + con_ep + "; rc=$?; wait; exit $rc'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string launched = fresh_dir("connect-launched");
  ASSERT_EQ(run_coordinator(kCrankOneSecond, launched).exit_code, 0);
  EXPECT_EQ(slurp(dir + "/run/trajectory.csv"), slurp(launched + "/trajectory.csv"));
  EXPECT_EQ(Summary(dir + "/run/summary.json").text("transport"), "connect");
}

// A constraint module that loaded another scene (a different mass) is refused at the handshake.
TEST(Transport, SceneDigestMismatchRefused) {
  const std::string dir = fresh_dir("digest");
  std::string other = slurp(source_path("scenes/slider_crank.pbtxt"));
  const auto at = other.find("mass: 1.0");
  ASSERT_NE(at, std::string::npos);
  other.replace(at, 9, "mass: 2.0");
  std::ofstream(dir + "/other.pbtxt") << other;
  const std::string scene = source_path("scenes/slider_crank.pbtxt");
  const std::string dyn_ep = "ipc://" + dir + "/dyn", con_ep = "ipc://" + dir + "/con";
  const std::string modules = bin_path("dynamics_module") + " --bind --idle-timeout-ms 3000 --scene " + scene +
                              " --endpoint " + dyn_ep + " & " + bin_path("constraint_module") +
                              " --bind --idle-timeout-ms 3000 --scene " + dir + "/other.pbtxt --endpoint " + con_ep + " & ";
  const CommandResult r = run_command("sh -c '" + modules + bin_path("coordinator") + " --no-plot --timeout-ms 3000 --out " +
                                      dir + "/run " + kCrankOneSecond + " --dynamics-endpoint " + dyn_ep +
                                      " --constraint-endpoint " + con_ep + "; rc=$?; wait; exit $rc'");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("scene digest differs: Hello.scene_digest is 0x"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("constraint module"), std::string::npos) << r.output;
  const Summary s(dir + "/run/summary.json");
  EXPECT_NE(s.text("status").find("handshake"), std::string::npos) << s.text("status");
}

// A module executable that dies at once: the coordinator names it, its pid and its exit status,
// and stops well within the receive timeout (it watches the child while it waits).
TEST(Transport, DeadModuleNamedQuickly) {
  const std::string out = fresh_dir("dead");
  const auto start = std::chrono::steady_clock::now();
  const CommandResult r = run_coordinator(kCrankOneSecond + " --timeout-ms 20000 --dynamics-module /bin/false", out);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("dynamics module (pid"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("exited with status 1"), std::string::npos) << r.output;
  EXPECT_LT(seconds, 10.0) << "the 20 s receive timeout was waited out";  // generous: a shared machine
  // The outputs exist and say why the run stopped.
  EXPECT_NE(Summary(out + "/summary.json").text("status").find("peer_failed"), std::string::npos);
  EXPECT_EQ(Csv(out + "/trajectory.csv").rows(), 0u);
}

}  // namespace
}  // namespace stagger::test
