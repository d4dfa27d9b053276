// The transport edge: protobuf messages over ZeroMQ REQ/REP, every receive with a timeout.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include <zmq.hpp>

#include "stagger/security.hpp"
#include "stagger/shm.hpp"
#include "stagger_core/error.hpp"
#include "stagger_proto/messages.pb.h"

namespace stagger::wire {

/// 2: the solver configuration as one typed message (Hello.solver), typed error codes and origin
/// (ErrorReply.code, .origin), the standard FNV-1a offset basis of the scene digest, Step without
/// its per-step copies of the settings, typed checkpoint totals.
inline constexpr std::uint32_t kProtocolVersion = 2;

/// A scene digest as it is printed: 0x and 16 hex digits.
std::string hex_digest(std::uint64_t digest);

/// stagger::ErrorCode <-> ErrorReply.code.
ErrorReply::Code wire_code(stagger::ErrorCode code);
stagger::ErrorCode code_of(ErrorReply::Code code);

struct ChannelStats {
  std::uint64_t messages = 0;  // sent + received
  std::uint64_t bytes = 0;     // payload bytes sent + received
};

/// A module's request handler: returns the reply body for one request.
using Handler = std::function<Reply(const Request&)>;

/// The same, writing into a reply the caller keeps from call to call (transport direct): a reply
/// of the same type reuses its storage, so a pass allocates no message.
using InPlaceHandler = std::function<void(const Request&, Reply&)>;

/// The body `m` of a reply that may hold an earlier answer, emptied with its storage kept: what an
/// in-place handler writes into.
template <class Message>
Message* fresh(Message* m) {
  m->Clear();
  return m;
}

/// The coordinator's end of a link to one module: sends a Request, waits for its Reply.
class Client {
 public:
  /// Transport "direct": no socket; each request is handed to `handler` in this thread as it is
  /// (no serialization: the same message objects, the same doubles), and counted as the bytes it
  /// would take on a socket (ByteSizeLong).
  Client(std::string name, InPlaceHandler handler);

  /// bind = true: bind `endpoint` (may end in ":*" for an OS-chosen tcp port); false: connect,
  /// with CURVE if `curve` is given, and a failed handshake (a refused key, CURVE on one side
  /// only) is reported as Error(handshake) by call() instead of waiting out the timeout.
  Client(zmq::context_t& ctx, std::string name, const std::string& endpoint, bool bind,
         std::chrono::milliseconds timeout, const std::optional<CurveClient>& curve = std::nullopt);

  /// Transport shm: no socket; requests go through link `link` of `segment` (the module's doorbell
  /// rung with each), replies are awaited there (stagger/shm.hpp).
  Client(std::string name, std::shared_ptr<shm::Segment> segment, int link, std::chrono::milliseconds timeout,
         shm::SpinPolicy policy = {});

  /// From now on every request goes through link `link` of `segment` instead of the socket (after
  /// the handshake over the socket: the data plane of transport shm).
  void attach_shm(std::shared_ptr<shm::Segment> segment, int link, shm::SpinPolicy policy = {});
  bool shared_memory() const { return segment_ != nullptr; }

  /// The endpoint actually bound or connected (with the OS-chosen port resolved).
  const std::string& endpoint() const { return endpoint_; }
  const std::string& name() const { return name_; }
  /// The name every error of this client starts with ("dynamics module (pid 123)").
  void set_name(std::string name) { name_ = std::move(name); }

  /// Called about every 50 ms while waiting; may throw to abort the wait (a dead child).
  void set_liveness_check(std::function<void()> check) { liveness_ = std::move(check); }

  /// Sends `request` (its seq is set here) and returns the reply, or nullopt on timeout. After a
  /// timeout the call may be retried: the next request goes out, and a late reply to the one that
  /// timed out is dropped.
  /// Throws stagger::Error(bad_message) if the reply does not parse or echoes another seq.
  [[nodiscard]] std::optional<Reply> call(Request& request);

  /// As call(), into `reply` (whose storage is reused on transport direct); false on timeout.
  [[nodiscard]] bool call_into(Request& request, Reply& reply);

  /// call_into in two halves, so that requests to several modules are handled at once (the dynamics
  /// modules of a scene split into subsystems): send() sends `request` (transport direct: handles it
  /// into `reply` at once), receive() waits for its reply into `reply`. false: timed out (the send, or
  /// the reply).
  [[nodiscard]] bool send(Request& request, Reply& reply);
  [[nodiscard]] bool receive(const Request& request, Reply& reply);

  /// Transport shm: the next reply to the request of sequence number `seq` that has more than one
  /// (a Step with count > 1: one StepDone per step); false on timeout.
  [[nodiscard]] bool receive_into(std::uint64_t seq, Reply& reply);

  const ChannelStats& stats() const { return stats_; }
  void set_timeout(std::chrono::milliseconds timeout) { timeout_ = timeout; }
  /// Every later request carries this session (HelloReply.session of the module; 0: none).
  void set_session(std::uint64_t session) { session_ = session; }
  std::chrono::milliseconds timeout() const { return timeout_; }

 private:
  bool wait_for(short events, std::chrono::steady_clock::time_point deadline);
  bool call_shm(Request& request, Reply& reply);
  bool send_shm(Request& request, std::chrono::steady_clock::time_point deadline);
  bool receive_shm(std::uint64_t seq, Reply& reply, std::chrono::steady_clock::time_point deadline);
  void tick();  // the liveness check and the handshake monitor, between waits

  zmq::socket_t socket_;
  std::unique_ptr<HandshakeMonitor> monitor_;
  InPlaceHandler direct_;
  std::string name_;
  std::string endpoint_;
  std::chrono::milliseconds timeout_;
  std::function<void()> liveness_;
  std::uint64_t seq_ = 0;
  std::uint64_t session_ = 0;
  ChannelStats stats_;
  std::shared_ptr<shm::Segment> segment_;  // transport shm
  int link_ = 0;
  shm::SpinPolicy policy_;
};

/// While a module handles a request that came through shared memory: sends more replies to it before
/// the handler's own (the StepDone of each step of a Step with count > 1, as it is done).
class Emitter {
 public:
  virtual ~Emitter() = default;
  /// Sends `reply` (its seq is set here); false if the client has sent a new request meanwhile
  /// (it no longer waits for these: stop and answer that one).
  virtual bool emit(Reply& reply) = 0;
  /// Whether the client has sent a new request meanwhile.
  virtual bool cancelled() const = 0;
};

/// The emitter of the request being handled in this thread, or null (not over shared memory).
Emitter* current_emitter();

/// Over sockets: `work` runs once the reply to the request being handled in this thread has been sent,
/// before the next request is read (a Step batch computes its next step while the coordinator reads
/// this one's reply). False, and nothing kept, where no socket serves this request (transport direct,
/// shared memory, a replay).
bool after_reply(std::function<void()> work);

/// Handles one serialized request: parses it, calls the handler (an exception becomes an
/// ErrorReply), returns the serialized reply. `shutdown` is set for a Shutdown request.
std::string handle_bytes(const Handler& handler, const void* data, std::size_t size, bool* shutdown);

/// The same for a request already parsed (transport direct): an exception becomes an ErrorReply,
/// the reply echoes the request's seq.
Reply handle_request(const Handler& handler, const Request& request);
void handle_request_into(const InPlaceHandler& handler, const Request& request, Reply& reply);

/// One session at a time (docs/protocol.md, "Sessions"): a Hello answered without error opens a
/// session with a random token (HelloReply.session); from then on, a request that does not carry it
/// (a second coordinator's Hello, a stranger's Apply or Shutdown) is refused with an ErrorReply and
/// changes nothing. A Shutdown of the session closes it. Requests before any session pass, as before.
class SessionGate {
 public:
  explicit SessionGate(std::string role) : role_(std::move(role)) {}
  /// Whether `request` may be handled; if not, `refusal` holds the ErrorReply. A session whose
  /// Hello.session_timeout_ms passed without a request of it (its coordinator is gone: killed, its host
  /// unreachable) has ended first: a new Hello opens the next one, a late request of the old one is
  /// refused saying so (one line on stderr when it ends).
  bool admit(const Request& request, Reply& refusal);
  /// After the handler answered `request` with `reply`: opens or closes the session.
  void answered(const Request& request, Reply& reply);

 private:
  std::string role_;
  std::uint64_t token_ = 0;
  std::string holder_;  // Hello.client of the session
  std::string since_;   // when it opened (UTC, hh:mm:ss)
  std::chrono::milliseconds expiry_{0};  // Hello.session_timeout_ms (0: never)
  std::chrono::steady_clock::time_point last_;  // the session's last request
  std::uint64_t expired_ = 0;                   // the token of the session that ended so, for its late requests
  std::string expired_holder_;
};

/// `handler` behind a SessionGate of its own (both sockets of a module share it).
Handler gate_sessions(Handler handler, const std::string& role);

enum class ServeResult { shutdown, idle_timeout };

/// How a module serves: its endpoint, whether it binds it, its scene, when it gives up waiting,
/// and its CURVE identity (null: none, which is allowed on private endpoints only).
struct ServeOptions {
  std::string endpoint;
  bool bind = false;
  std::string scene_path;
  std::chrono::milliseconds idle_timeout{30000};
  std::shared_ptr<ModuleSecurity> security;
};

/// A module's whole serving life (run_server): 0 after Shutdown, 3 after the idle timeout.
using ServerFn = std::function<int(zmq::context_t&, const ServeOptions&)>;

/// A module's loop: receive a Request, reply with handler(request), until Shutdown or no
/// request for `idle_timeout`. A request that does not parse, or a handler that throws, gets
/// an ErrorReply naming the problem; the loop goes on.
/// `extra` (may be empty or return null) names a second socket served by the same handler: the
/// dynamics module's pass link, bound during the handshake.
/// `shared` (may be empty or return null) names the session's shared-memory segment once its Hello
/// opened one (transport shm): from then on the loop serves every link of that segment, and the
/// sockets only between waits (a stranger's Hello still gets its refusal).
[[nodiscard]] ServeResult serve(zmq::socket_t& socket, const Handler& handler,
                                std::chrono::milliseconds idle_timeout,
                                const std::function<zmq::socket_t*()>& extra = {},
                                const std::function<shm::Segment*()>& shared = {});

/// Opens a module's REP socket: connect to (or bind) `endpoint`. A bound socket off loopback
/// needs `security` (a CURVE server whose clients its Authenticator checks); without it the bind
/// is refused with Error(handshake) naming the endpoint.
/// `max_message_bytes` > 0 sets ZMQ_MAXMSGSIZE: a peer that sends a larger frame is disconnected
/// before the frame is buffered (max_message_bytes()).
zmq::socket_t open_server_socket(zmq::context_t& ctx, const std::string& endpoint, bool bind,
                                 const ModuleSecurity* security = nullptr, const std::string& domain = kModuleDomain,
                                 std::int64_t max_message_bytes = -1);

/// The largest request a module of a scene with n coordinates and `rows` constraint rows (all of
/// them, active or not) can need, with room to spare: 16 vectors of n + rows doubles and 64 KiB
/// (the largest real ones are Init, 3n + m, and Restore, about n + 4 rows).
inline std::int64_t max_message_bytes(int n, int rows) {
  return 8 * 16 * (static_cast<std::int64_t>(n) + rows) + 65536;
}

}  // namespace stagger::wire

namespace stagger::wire {

/// A module's answer to Hello: checks protocol version, role, scene digest and sizes, and
/// throws stagger::Error(handshake) naming the first mismatch.
HelloReply answer_hello(const Hello& hello, const std::string& role, std::uint64_t scene_digest, int n, int m);

/// Hello.peer_endpoint "shm://NAME": the pass link on link 1 of segment NAME.
inline const std::string kShmScheme = "shm://";

/// Maps the segment a Hello names (`name`, `token`: Hello.shm_segment, .shm_token; `field` says which
/// for errors) for the module `role`, and records the module's pid in it if it serves the segment.
/// Throws Error(handshake) naming the field and the segment when it is not this run's.
std::shared_ptr<shm::Segment> open_module_segment(const std::string& name, std::uint64_t token, const std::string& role,
                                                  const std::string& field = "Hello.shm_segment", bool server = true);

}  // namespace stagger::wire
