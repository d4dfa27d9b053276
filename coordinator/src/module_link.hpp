// Internal: the coordinator's link to one module (its process or thread and the socket to it),
// the CURVE setup for modules it connects to, and the private ipc directory of a run.
#pragma once

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <zmq.hpp>

#include "coordinator/process.hpp"
#include "coordinator/run.hpp"
#include "stagger/channel.hpp"
#include "stagger/record.hpp"
#include "stagger/vectors.hpp"

namespace stagger::coordinator {

// CURVE for the modules the coordinator connects to; none for the ones it starts (private
// endpoints only). Off loopback there is no connection in the clear.
struct CurveSetup {
  std::optional<wire::CurveClient> dynamics, constraint;
  std::vector<std::optional<wire::CurveClient>> more_dynamics;  // subsystems 2..K of a tcp launch
};

/// A comma-separated list of endpoints (or key files): --dynamics-endpoint of a scene split into subsystems.
std::vector<std::string> endpoint_list(const std::string& list);

/// The CURVE clients for the modules the coordinator connects to; refuses endpoints off loopback
/// without keys, and keys without such endpoints (Error(bad_scene) / Error(handshake)).
CurveSetup resolve_curve(const RunOptions& options);

/// The pass link of a dynamics module the coordinator connects to: beside its endpoint (the same
/// host on an OS-chosen port, or the same ipc directory); "" if there is no such place.
std::string pass_endpoint_beside(const std::string& endpoint);

/// The directory of this executable (the modules are found beside it).
std::string self_dir();

/// Error(interrupted, "stopped by SIGTERM") once a signal asked the run to stop (interrupt_signal()).
void throw_if_interrupted();

// One module: its process or thread, and the coordinator's socket to it.
class ModuleLink {
 public:
  /// `label`: which one of several modules of a role ("subsystem 'a'"), for every message naming it.
  explicit ModuleLink(std::string role, std::string label = "") : role_(std::move(role)), label_(std::move(label)) {}
  void set_label(std::string label) { label_ = std::move(label); }
  ~ModuleLink() { join(); }

  /// extra: more arguments (the per-run CURVE key files of a tcp launch).
  void launch_process(const std::string& exe, const std::string& endpoint, const std::string& scene_path,
                      const std::vector<std::string>& extra = {}) {
    std::vector<std::string> args{exe, "--scene", scene_path, "--endpoint", endpoint};
    args.insert(args.end(), extra.begin(), extra.end());
    child_ = std::make_unique<ChildProcess>(title(), std::move(args));
    client_->set_liveness_check([this] {
      throw_if_interrupted();
      child_->require_alive();
    });
    client_->set_name(describe());  // with the pid: every error of the socket names the process
  }

  /// While waiting on this link, also watch `other`'s process (on the pass link this module waits
  /// for the other one).
  void watch_also(ModuleLink& other) {
    peer_ = &other;
    if (!child_ || !other.child_) return;
    client_->set_liveness_check([this, &other] {
      throw_if_interrupted();
      child_->require_alive();
      other.child_->require_alive();
    });
  }

  void launch_thread(const InprocServer& server, zmq::context_t& ctx, const std::string& endpoint,
                     const std::string& scene_path) {
    thread_ = std::thread([this, server, &ctx, endpoint, scene_path] {
      try {
        wire::ServeOptions serve;
        serve.endpoint = endpoint;
        serve.scene_path = scene_path;
        (void)server(ctx, serve);
      } catch (const std::exception& e) {
        thread_error_ = e.what();
      }
    });
  }

  void open_direct(wire::InPlaceHandler handler) { client_ = std::make_unique<wire::Client>(title(), std::move(handler)); }

  void open(zmq::context_t& ctx, const std::string& endpoint, bool bind, std::chrono::milliseconds timeout,
            const std::optional<wire::CurveClient>& curve = std::nullopt) {
    client_ = std::make_unique<wire::Client>(ctx, title(), endpoint, bind, timeout, curve);
    // A module this coordinator connects to is named with where it is (another host, say).
    if (!bind && endpoint.rfind("inproc://", 0) != 0) at_ = " at " + endpoint;
    client_->set_liveness_check([] { throw_if_interrupted(); });
    timeout_ = timeout;
  }

  /// Transport shm: every later request goes through link `link` of `segment` (the liveness check
  /// stays: a dead module is named while the coordinator waits on shared memory too).
  void attach_shm(std::shared_ptr<wire::shm::Segment> segment, int link) {
    client_->attach_shm(std::move(segment), link, wire::shm::kNoSpin);
  }

  const std::string& endpoint() const { return client_->endpoint(); }
  void set_session(std::uint64_t session) { client_->set_session(session); }
  void set_timeout(std::chrono::milliseconds timeout) {
    client_->set_timeout(timeout);
    timeout_ = timeout;
  }
  std::int64_t pid() const { return child_ ? child_->pid() : static_cast<std::int64_t>(::getpid()); }
  wire::ChannelStats stats() const { return client_ ? client_->stats() : wire::ChannelStats{}; }

  /// Writes a line per call to `trace` (may be null): module, step, request and reply types and
  /// the sizes of their bodies (the envelope's seq excluded).
  void set_trace(std::FILE* trace) { trace_ = trace; }
  void set_recorder(wire::Recorder* recorder) { recorder_ = recorder; }

  /// Sends a request and returns its reply, which must have body `expected`.
  wire::Reply call(wire::Request& request, wire::Reply::BodyCase expected, const char* what, std::int64_t step, double t) {
    wire::Reply reply;
    call_into(request, reply, expected, what, step, t);
    return reply;
  }

  /// The same into `reply`, whose storage a reply of the same type reuses (transport direct).
  void call_into(wire::Request& request, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
                 std::int64_t step, double t);

  /// call_into in two halves (requests to several modules at once): send() sends the request (transport
  /// direct: answers it into `reply` at once), receive() waits for that reply and checks it.
  void send(wire::Request& request, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
            std::int64_t step, double t);
  void receive(const wire::Request& request, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
               std::int64_t step, double t);

  /// Transport shm: the next of the replies to the request of sequence number `seq` (a Step batch),
  /// checked as call_into checks its reply.
  void receive_into(std::uint64_t seq, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
                    std::int64_t step, double t);

  std::string describe() const { return child_ ? title() + " (pid " + std::to_string(child_->pid()) + ")" : title() + at_; }
  /// "dynamics module", "dynamics module of subsystem 'a'".
  std::string title() const { return role_ + " module" + (label_.empty() ? "" : " of " + label_); }

  /// Orderly end: Shutdown, then wait for the process (or thread) to go.
  void shutdown();

  /// Abort: kill the process.
  void kill() {
    if (child_) child_->stop(std::chrono::milliseconds(0));
  }

  void close_socket() { client_.reset(); }
  void join() {
    if (thread_.joinable()) thread_.join();
  }

 private:
  std::string role_;
  std::string label_;
  std::string at_;  // " at ENDPOINT" for a module connected to
  std::unique_ptr<wire::Client> client_;
  std::unique_ptr<ChildProcess> child_;
  std::thread thread_;
  std::string thread_error_;
  std::chrono::milliseconds timeout_{0};
  std::FILE* trace_ = nullptr;
  wire::Recorder* recorder_ = nullptr;
  ModuleLink* peer_ = nullptr;  // the other module, on the pass link (watch_also)

  // The trace line and the record of an answered request.
  void note(const wire::Request& request, const wire::Reply& reply, std::int64_t step);
  // What call_into and receive_into do with the answer: a timeout, an ErrorReply, the wrong type.
  void check_reply(bool answered, const wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
                   std::int64_t step, double t);
};

/// Init (docs/protocol.md): the module's state at step `step` (0: the initial state at t0) and time t.
/// events_fired (a restart): the scene's events fired by then; empty: the module keeps its own.
inline void send_init(ModuleLink& link, const Eigen::VectorXd& q, const Eigen::VectorXd& v, const Eigen::VectorXd& a,
                      const Eigen::VectorXd& lambda, std::int64_t step, double t,
                      const std::vector<bool>& events_fired = {}) {
  wire::Request request;
  wire::Init* init = request.mutable_init();
  wire::put(q, init->mutable_q());
  wire::put(v, init->mutable_v());
  wire::put(a, init->mutable_a());
  wire::put(lambda, init->mutable_lambda());
  init->set_step(step);
  init->set_t(t);
  for (bool fired : events_fired) init->add_events_fired(fired);
  link.call(request, wire::Reply::kAck, "Init", step, t);
}

}  // namespace stagger::coordinator
