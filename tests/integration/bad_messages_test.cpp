// Bad messages to a real module process (bound on a private ipc endpoint): wrong sizes, another
// protocol version or scene, the wrong role, an unknown or missing message type, truncated and
// random bytes, NaN, calls out of order. Each gets an ErrorReply naming the message and field; the
// module neither crashes nor hangs and still answers the next request. Every receive has a timeout.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <optional>

#include <zmq.hpp>

#include "scene_io/scene.hpp"
#include "stagger/channel.hpp"
#include "stagger/solver_config.hpp"
#include "stagger_proto/messages.pb.h"
#include "test_support.hpp"

namespace stagger::test {
namespace {

class ModuleUnderTest {
 public:
  ModuleUnderTest(const std::string& program, const std::string& name) : dir_(fresh_dir(name)) {
    endpoint_ = "ipc://" + dir_ + "/module";
    pid_ = ::fork();
    if (pid_ == 0) {
      const std::string exe = bin_path(program), scene = source_path("scenes/pendulum.pbtxt");
      ::execl(exe.c_str(), exe.c_str(), "--bind", "--idle-timeout-ms", "20000", "--scene", scene.c_str(), "--endpoint",
              endpoint_.c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
    connect();
  }
  ~ModuleUnderTest() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }

  // Sends raw bytes; returns the reply bytes, or nullopt after 5 s. A REQ socket that timed out is
  // replaced, so one lost reply does not wedge the test.
  std::optional<std::string> send_bytes(const std::string& bytes) {
    (void)socket_->send(zmq::buffer(bytes), zmq::send_flags::none);
    zmq::pollitem_t item{socket_->handle(), 0, ZMQ_POLLIN, 0};
    if (zmq::poll(&item, 1, std::chrono::milliseconds(5000)) <= 0) {
      connect();
      return std::nullopt;
    }
    zmq::message_t reply;
    (void)socket_->recv(reply, zmq::recv_flags::dontwait);
    return reply.to_string();
  }

  // Sends a request; returns the reply's error message ("" if it is not an error).
  // After a good Hello, the requests carry its session (HelloReply.session), as the coordinator's do.
  std::string error_of(wire::Request request) {
    request.set_seq(++seq_);
    if (session_ != 0 && request.session() == 0) request.set_session(session_);
    const auto bytes = send_bytes(request.SerializeAsString());
    if (!bytes) return "<no reply within 5 s>";
    wire::Reply reply;
    if (!reply.ParseFromString(*bytes)) return "<reply does not parse>";
    EXPECT_EQ(reply.seq(), seq_);
    if (reply.has_hello()) {
      EXPECT_NE(reply.hello().session(), 0u) << "a Hello answered without opening a session";
      session_ = reply.hello().session();
    }
    return reply.has_error() ? reply.error().message() : "";
  }

  bool running() { return ::waitpid(pid_, nullptr, WNOHANG) == 0; }

  /// The module's peak resident memory (VmHWM, kB), or -1.
  long peak_memory_kb() const {
    std::ifstream status("/proc/" + std::to_string(pid_) + "/status");
    for (std::string line; std::getline(status, line);) {
      if (line.rfind("VmHWM:", 0) == 0) return std::stol(line.substr(6));
    }
    return -1;
  }

 private:
  void connect() {
    socket_.emplace(ctx_, zmq::socket_type::req);
    socket_->set(zmq::sockopt::linger, 0);
    socket_->connect(endpoint_);
  }
  std::string dir_, endpoint_;
  pid_t pid_ = -1;
  zmq::context_t ctx_{1};
  std::optional<zmq::socket_t> socket_;
  std::uint64_t seq_ = 0;
  std::uint64_t session_ = 0;
};

wire::Request hello(const std::string& role) {
  const auto scene = scene_model::load_scene_file(source_path("scenes/pendulum.pbtxt"));
  wire::Request r;
  wire::Hello* h = r.mutable_hello();
  h->set_protocol_version(wire::kProtocolVersion);
  h->set_expected_role(role);
  h->set_scene_digest(scene_model::scene_digest(scene.scene));
  h->set_n(2);
  h->set_m(1);
  h->set_h(0.01);
  wire::put(core::SolverConfig{}, h->mutable_solver());  // staggered, eps 1e-8, the defaults
  return r;
}

wire::Request init(int n_q) {
  wire::Request r;
  for (int i = 0; i < n_q; ++i) r.mutable_init()->add_q(i == 0 ? 1.0 : 0.0);
  for (int i = 0; i < 2; ++i) {
    r.mutable_init()->add_v(0.0);
    r.mutable_init()->add_a(i == 1 ? -9.81 : 0.0);
  }
  r.mutable_init()->add_lambda(0.0);
  return r;
}

void expect_contains(const std::string& got, const std::string& want, const char* what) {
  EXPECT_NE(got.find(want), std::string::npos) << what << ": expected '" << want << "' in '" << got << "'";
}

TEST(BadMessages, DynamicsModuleNamesEveryProblemAndGoesOn) {
  ModuleUnderTest m("dynamics_module", "badmsg-dyn");
  // Random and truncated bytes.
  const auto junk = m.send_bytes(std::string("\x0a\xff\xff\xff\xff\x0f garbage", 14));
  ASSERT_TRUE(junk.has_value());
  wire::Reply reply;
  ASSERT_TRUE(reply.ParseFromString(*junk));
  expect_contains(reply.error().message(), "does not parse as stagger.wire.Request", "random bytes");
  const std::string full = hello("dynamics").SerializeAsString();
  const auto cut = m.send_bytes(full.substr(0, full.size() / 2));
  ASSERT_TRUE(cut.has_value());
  ASSERT_TRUE(reply.ParseFromString(*cut));
  expect_contains(reply.error().message(), "does not parse", "truncated Hello");

  // Out of order, before the handshake.
  wire::Request predict;
  predict.mutable_predict()->set_step(1);
  expect_contains(m.error_of(predict), "Predict before Hello", "Predict first");

  // Handshake mismatches.
  wire::Request h = hello("dynamics");
  h.mutable_hello()->set_protocol_version(wire::kProtocolVersion + 1);
  expect_contains(m.error_of(h), "Hello.protocol_version is " + std::to_string(wire::kProtocolVersion + 1), "version");
  h = hello("dynamics");
  h.mutable_hello()->set_scene_digest(12345);
  expect_contains(m.error_of(h), "scene digest differs: Hello.scene_digest is 0x0000000000003039, the scene this module loaded has 0x", "digest");
  expect_contains(m.error_of(hello("constraint")), "Hello.expected_role is 'constraint', this is the dynamics module", "role");
  h = hello("dynamics");
  h.mutable_hello()->set_n(3);
  expect_contains(m.error_of(h), "Hello.n is 3, the scene has 2", "n");

  // A message with no body (an unknown type to this module).
  expect_contains(m.error_of(wire::Request()), "unexpected request type", "no body");

  // Now a good handshake, then size errors and calls out of order.
  EXPECT_EQ(m.error_of(hello("dynamics")), "");
  expect_contains(m.error_of(init(3)), "Init.q has 3 entries, expected 2", "Init size");
  EXPECT_EQ(m.error_of(init(2)), "");
  wire::Request restart = init(2);  // a restart (local extrapolation) with the fired flags of events the scene lacks
  restart.mutable_init()->set_step(1);
  restart.mutable_init()->add_events_fired(true);
  expect_contains(m.error_of(restart), "Init.events_fired has 1 flags, the scene 0 events", "events_fired");
  wire::Request apply;
  apply.mutable_apply()->add_f(0.0);
  apply.mutable_apply()->add_f(0.0);
  expect_contains(m.error_of(apply), "Apply before Predict", "Apply first");
  predict.mutable_predict()->set_step(5);
  predict.mutable_predict()->set_predictor(1);
  expect_contains(m.error_of(predict), "Predict.step is 5, expected 1", "step");
  predict.mutable_predict()->set_step(1);
  predict.mutable_predict()->set_predictor(7);
  expect_contains(m.error_of(predict), "Predict.predictor is 7, expected 0..3", "predictor");
  predict.mutable_predict()->set_predictor(1);
  EXPECT_EQ(m.error_of(predict), "");
  wire::Request short_apply;
  short_apply.mutable_apply()->add_f(0.0);
  expect_contains(m.error_of(short_apply), "f has 1 entries, expected 2", "Apply size");
  wire::Request nan_apply;
  nan_apply.mutable_apply()->add_f(std::numeric_limits<double>::quiet_NaN());
  nan_apply.mutable_apply()->add_f(0.0);
  expect_contains(m.error_of(nan_apply), "not finite", "NaN");
  // Still answering, and a clean shutdown.
  EXPECT_EQ(m.error_of(apply), "");
  wire::Request shutdown;
  shutdown.mutable_shutdown();
  EXPECT_EQ(m.error_of(shutdown), "");
}

TEST(BadMessages, ConstraintModuleNamesEveryProblemAndGoesOn) {
  ModuleUnderTest m("constraint_module", "badmsg-con");
  wire::Request h = hello("constraint");
  h.mutable_hello()->mutable_solver()->set_method_name("nosuch");
  expect_contains(m.error_of(h), "unknown constraint solver 'nosuch'", "method");
  h = hello("constraint");
  h.mutable_hello()->mutable_solver()->set_eps(-1.0);
  expect_contains(m.error_of(h), "eps must be a finite value >= 0", "eps");
  h = hello("constraint");
  h.mutable_hello()->mutable_solver()->set_method_name("baumgarte");
  h.mutable_hello()->mutable_solver()->set_gamma(-1.0);
  expect_contains(m.error_of(h), "Baumgarte gains gamma, alpha, beta must be >= 0", "gain");
  h = hello("constraint");
  h.mutable_hello()->mutable_solver()->set_max_passes(0);
  expect_contains(m.error_of(h), "Hello.solver.max_passes is 0, expected >= 1", "max_passes");
  h = hello("constraint");
  h.mutable_hello()->mutable_solver()->set_predictor(4);
  expect_contains(m.error_of(h), "Hello.solver.predictor is 4, expected 0..3", "predictor");
  EXPECT_EQ(m.error_of(hello("constraint")), "");
  EXPECT_EQ(m.error_of(init(2)), "");
  wire::Request restart = init(2);  // a restart (local extrapolation) with the fired flags of events the scene lacks
  restart.mutable_init()->set_step(1);
  restart.mutable_init()->add_events_fired(true);
  expect_contains(m.error_of(restart), "Init.events_fired has 1 flags, the scene 0 events", "events_fired");
  wire::Request pass;
  pass.mutable_pass()->set_step(1);
  for (int i = 0; i < 2; ++i) {
    pass.mutable_pass()->mutable_point()->add_q(i == 0 ? 1.0 : 0.0);
    pass.mutable_pass()->mutable_point()->add_v(0.0);
    pass.mutable_pass()->mutable_point()->add_w(0.0);
    pass.mutable_pass()->mutable_point()->add_hq(i == 0 ? 1.0 : 0.0);
  }
  expect_contains(m.error_of(pass), "Pass.point.a_free has 0 entries, expected 2", "missing field");
  pass.mutable_pass()->mutable_point()->add_a_free(0.0);
  pass.mutable_pass()->mutable_point()->add_a_free(-9.81);
  EXPECT_EQ(m.error_of(pass), "");
  wire::Request nan_pass = pass;
  nan_pass.mutable_pass()->mutable_point()->set_w(0, std::numeric_limits<double>::infinity());
  expect_contains(m.error_of(nan_pass), "is not finite", "Inf");
  wire::Request commit;
  commit.mutable_con_commit()->set_step(1);
  expect_contains(m.error_of(commit), "ConCommit.q has 0 entries, expected 2", "commit size");
  // Only the last commit can be rolled back (there is none yet).
  wire::Request rollback;
  rollback.mutable_rollback()->set_step(5);
  expect_contains(m.error_of(rollback), "Rollback.step is 5, but the last commit is of step 0", "rollback");
  EXPECT_TRUE(m.running());
  wire::Request shutdown;
  shutdown.mutable_shutdown();
  EXPECT_EQ(m.error_of(shutdown), "");
}

// A peer that is not the expected module: a constraint module given as the dynamics endpoint.
TEST(BadMessages, WrongPeerRefusedAtHandshake) {
  const std::string dir = fresh_dir("wrong-peer");
  const std::string scene = source_path("scenes/pendulum.pbtxt");
  const std::string ep = "ipc://" + dir + "/con";
  const CommandResult r = run_command("sh -c '" + bin_path("constraint_module") + " --bind --idle-timeout-ms 3000 --scene " +
                                      scene + " --endpoint " + ep + " & " + bin_path("coordinator") +
                                      " --no-plot --timeout-ms 3000 --out " + dir + "/run --scene " + scene +
                                      " --dynamics-endpoint " + ep + " --constraint-endpoint " + ep +
                                      "; rc=$?; kill %1 2>/dev/null; wait; exit $rc'");
  EXPECT_NE(r.exit_code, 0);
  expect_contains(r.output, "Hello.expected_role is 'dynamics', this is the constraint module", "wrong peer");
}

// Issue 12 item 9: a frame larger than any request of the scene can be (wire::max_message_bytes,
// 64 KiB plus 16 vectors of n + m doubles: 68 KiB for the pendulum) is refused by the socket before it
// is buffered: 64 MB sent, no reply, the module's peak memory stays far below it, and it answers the
// next client.
TEST(BadMessages, OversizedFrameIsRefusedUnbuffered) {
  ModuleUnderTest m("dynamics_module", "badmsg-huge");
  EXPECT_EQ(m.error_of(hello("dynamics")), "");
  EXPECT_FALSE(m.send_bytes(std::string(64u << 20, 'x')).has_value());
  const long peak = m.peak_memory_kb();
  EXPECT_GT(peak, 0);
  EXPECT_LT(peak, 32 * 1024) << "kB: the 64 MB frame was buffered";
  EXPECT_TRUE(m.running());
  EXPECT_EQ(m.error_of(hello("dynamics")), "");  // a new connection (send_bytes reconnected)
}

}  // namespace
}  // namespace stagger::test
