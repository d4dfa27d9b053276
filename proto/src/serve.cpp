#include <unistd.h>

#include <cstdio>
#include <ctime>
#include <memory>
#include <random>
#include <cstring>
#include <exception>
#include <optional>

#include "stagger/channel.hpp"
#include "stagger_core/error.hpp"

namespace stagger::wire {

zmq::socket_t open_server_socket(zmq::context_t& ctx, const std::string& endpoint, bool bind,
                                 const ModuleSecurity* security, const std::string& domain, std::int64_t max_message_bytes) {
  zmq::socket_t socket(ctx, zmq::socket_type::rep);
  socket.set(zmq::sockopt::linger, 0);
  if (max_message_bytes > 0) socket.set(zmq::sockopt::maxmsgsize, max_message_bytes);
  socket.set(zmq::sockopt::sndtimeo, 5000);
  if (!is_private_endpoint(endpoint) && !(bind && security)) {
    throw Error(ErrorCode::handshake,
                std::string(bind ? "refusing to listen on " : "refusing to connect in the clear to ") + endpoint +
                    ": off loopback a module listens only with CURVE (--bind --curve-key FILE --curve-clients "
                    "FILE|DIR; stagger_keygen makes keys), or use tcp://127.0.0.1 or ipc://");
  }
  if (security) {
    make_curve_server(socket, security->key, domain);
  } else {
    // A ZAP domain even without CURVE: libzmq then refuses ZMTP 1.0 peers, whose framing random bytes
    // from a stray client can take, and which held a REP socket until that client went (issue 12).
    socket.set(zmq::sockopt::zap_domain, domain);
  }
  if (bind) {
    socket.bind(endpoint);
  } else {
    socket.connect(endpoint);
  }
  return socket;
}

namespace {

std::string body_name(const Request& request) {
  const auto* field = Request::descriptor()->FindFieldByNumber(static_cast<int>(request.body_case()));
  return field ? field->name() : std::string("empty");
}

std::uint64_t random_token() {
  std::random_device device;
  std::uint64_t token = 0;
  while (token == 0) token = (static_cast<std::uint64_t>(device()) << 32) ^ device();
  return token;
}

}  // namespace

bool SessionGate::admit(const Request& request, Reply& refusal) {
  const auto now = std::chrono::steady_clock::now();
  if (token_ != 0 && expiry_.count() > 0 && now - last_ > expiry_) {
    std::fprintf(stderr, "%s module: the session with %s (since %s UTC) ended: no request for %lld ms "
                         "(Hello.session_timeout_ms); waiting for a new one\n",
                 role_.c_str(), holder_.c_str(), since_.c_str(), static_cast<long long>(expiry_.count()));
    expired_ = token_;
    expired_holder_ = holder_;
    token_ = 0;
  }
  if (token_ == 0 && request.session() != 0 && request.session() == expired_ && !request.has_hello()) {
    refusal.Clear();
    ErrorReply* error = refusal.mutable_error();
    error->set_code(ErrorReply::BAD_MESSAGE);
    error->set_message(role_ + " module: request '" + body_name(request) + "' refused: its session (with " + expired_holder_ +
                       ") ended after " + std::to_string(expiry_.count()) + " ms without a request; nothing changed");
    error->set_origin(role_);
    return false;
  }
  if (token_ == 0 || request.session() == token_) {
    if (token_ != 0) last_ = now;
    return true;
  }
  refusal.Clear();
  ErrorReply* error = refusal.mutable_error();
  if (request.has_hello()) {
    error->set_code(ErrorReply::HANDSHAKE);
    error->set_message(role_ + " module: busy: in a session with " + holder_ + " since " + since_ +
                       " UTC; it serves one session at a time (this Hello is refused, that session goes on)");
  } else {
    error->set_code(ErrorReply::BAD_MESSAGE);
    error->set_message(role_ + " module: request '" + body_name(request) + "' refused: it is not of the session (with " +
                       holder_ + ") this module serves (Request.session differs); nothing changed");
  }
  error->set_origin(role_);
  return false;
}

void SessionGate::answered(const Request& request, Reply& reply) {
  // The silence that ends a session is counted from the session's last answer (a Step of many passes, or a
  // batch of steps, may take long: that is not the coordinator's silence).
  last_ = std::chrono::steady_clock::now();
  if (reply.has_error()) return;
  if (request.has_hello() && reply.has_hello()) {
    if (token_ == 0) {
      token_ = random_token();
      holder_ = request.hello().client().empty() ? std::string("a coordinator") : request.hello().client();
      const std::time_t now = std::time(nullptr);
      char when[16];
      std::strftime(when, sizeof when, "%H:%M:%S", std::gmtime(&now));
      since_ = when;
    }
    expiry_ = std::chrono::milliseconds(request.hello().session_timeout_ms());
    last_ = std::chrono::steady_clock::now();
    reply.mutable_hello()->set_session(token_);
  } else if (request.has_shutdown()) {
    token_ = 0;
  }
}

Handler gate_sessions(Handler handler, const std::string& role) {
  auto gate = std::make_shared<SessionGate>(role);
  return [gate, handler = std::move(handler)](const Request& request) {
    Reply reply;
    if (!gate->admit(request, reply)) return reply;
    reply = handler(request);
    gate->answered(request, reply);
    return reply;
  };
}

Reply handle_request(const Handler& handler, const Request& request) {
  Reply reply;
  handle_request_into([&handler](const Request& r, Reply& out) { out = handler(r); }, request, reply);
  return reply;
}

void handle_request_into(const InPlaceHandler& handler, const Request& request, Reply& reply) {
  try {
    handler(request, reply);
  } catch (const Error& e) {
    reply.Clear();
    reply.mutable_error()->set_message(e.what());
    reply.mutable_error()->set_code(wire_code(e.code()));
    reply.mutable_error()->set_origin(e.origin());
  } catch (const std::exception& e) {
    reply.Clear();
    reply.mutable_error()->set_message(e.what());
  }
  reply.set_seq(request.seq());
}

std::string handle_bytes(const Handler& handler, const void* data, std::size_t size, bool* shutdown) {
  Request request;
  Reply reply;
  *shutdown = false;
  if (!request.ParseFromArray(data, static_cast<int>(size))) {
    reply.mutable_error()->set_message("request of " + std::to_string(size) +
                                       " bytes does not parse as stagger.wire.Request");
  } else {
    reply = handle_request(handler, request);
    *shutdown = request.has_shutdown() && !reply.has_error();  // a refused Shutdown (not the session's) stops nothing
  }
  reply.set_seq(request.seq());
  // Fault injection (tests only): a reply that is not a message.
  if (reply.has_error() && reply.error().message().find("__garbage__") != std::string::npos) {
    return std::string("\xff\xfe not a protobuf message", 26);
  }
  return reply.SerializeAsString();
}

namespace {

thread_local std::function<void()>* pending_work = nullptr;  // after_reply's slot, while a socket's request is handled

// One request from a socket that polled readable: handled, answered, then the work the handler left for
// after the reply (after_reply). False when it was a Shutdown.
bool serve_one(zmq::socket_t& s, const Handler& handler, bool& failed) {
  zmq::message_t in;
  if (!s.recv(in, zmq::recv_flags::dontwait)) return true;
  bool stop = false;
  std::function<void()> work;
  pending_work = &work;
  const std::string out = handle_bytes(handler, in.data(), in.size(), &stop);
  pending_work = nullptr;
  if (!s.send(zmq::buffer(out), zmq::send_flags::none)) failed = true;
  if (work && !stop && !failed) work();
  return !stop;
}

// Polls the sockets for `timeout` and serves what arrived. idle_timeout / shutdown / nullopt (go on).
std::optional<ServeResult> serve_sockets(zmq::socket_t& socket, const Handler& handler, std::chrono::milliseconds timeout,
                                         const std::function<zmq::socket_t*()>& extra, bool* any) {
  zmq::socket_t* second = extra ? extra() : nullptr;
  zmq::pollitem_t items[2] = {{socket.handle(), 0, ZMQ_POLLIN, 0}, {second ? second->handle() : nullptr, 0, ZMQ_POLLIN, 0}};
  const int ready = zmq::poll(items, second ? 2 : 1, timeout);
  if (any) *any = ready > 0;
  for (int i = 0; i < (second ? 2 : 1); ++i) {
    if (!(items[i].revents & ZMQ_POLLIN)) continue;
    bool failed = false;
    if (!serve_one(i == 0 ? socket : *second, handler, failed)) return ServeResult::shutdown;
    if (failed) return ServeResult::idle_timeout;
  }
  return std::nullopt;
}

thread_local Emitter* current = nullptr;

// Whether the coordinator that made the segment lives: nobody will read a reply once it is gone.
bool coordinator_alive(const shm::Segment& segment) { return shm::process_alive(segment.header().creator_pid); }

// Writes `reply` as the next frame of the link's replies, once there is room (bounded by `deadline`;
// `tick` may stop the wait). A reply larger than the frame becomes an ErrorReply saying so.
bool write_reply(shm::Segment& segment, shm::LinkHeader& link, Reply& reply, std::chrono::steady_clock::time_point deadline,
                 const std::function<bool()>& tick, bool lazy = false) {
  if (!shm::wait_room(link.reply, deadline, shm::SpinPolicy{}, tick)) return false;
  std::size_t size = reply.ByteSizeLong();
  if (size > segment.capacity()) {
    const std::uint64_t seq = reply.seq();
    reply.Clear();
    reply.set_seq(seq);
    reply.mutable_error()->set_message("reply of " + std::to_string(size) + " bytes exceeds the shared-memory frame of " +
                                       std::to_string(segment.capacity()) + " bytes");
    size = reply.ByteSizeLong();
  }
  const std::uint32_t index = link.reply.seq.load(std::memory_order_relaxed);
  reply.SerializeWithCachedSizesToArray(segment.frame(link.reply, index));
  shm::publish(segment, link.reply, static_cast<std::uint32_t>(size), lazy);
  return true;
}

class LinkEmitter final : public Emitter {
 public:
  LinkEmitter(shm::Segment& segment, shm::LinkHeader& link, std::uint64_t seq, std::chrono::milliseconds patience)
      : segment_(segment), link_(link), seq_(seq), patience_(patience) {}
  bool emit(Reply& reply) override {
    reply.set_seq(seq_);
    // A full ring waits for the client to read (it may sleep); a new request of its ends the wait.
    return !cancelled() && write_reply(segment_, link_, reply, std::chrono::steady_clock::now() + patience_,
                                       [this] { return !cancelled() && coordinator_alive(segment_); }, true);
  }
  bool cancelled() const override {
    return link_.request.seq.load(std::memory_order_acquire) != link_.request.read.load(std::memory_order_relaxed);
  }

 private:
  shm::Segment& segment_;
  shm::LinkHeader& link_;
  std::uint64_t seq_;
  std::chrono::milliseconds patience_;
};

// Answers the next request of a shared-memory link (the same bytes a socket would carry). False:
// it was the session's Shutdown.
bool serve_frame(shm::Segment& segment, shm::LinkHeader& link, const Handler& handler, std::chrono::milliseconds patience) {
  const std::uint32_t index = link.request.read.load(std::memory_order_relaxed);
  const std::uint32_t size = segment.frame_size(link.request, index);
  Request request;
  Reply reply;
  const bool parsed = size <= segment.capacity() && request.ParseFromArray(segment.frame(link.request, index), static_cast<int>(size));
  shm::consume(link.request);  // taken: a new request from here on cancels a batch of replies
  bool stop = false;
  if (!parsed) {
    reply.mutable_error()->set_message("request of " + std::to_string(size) + " bytes does not parse as stagger.wire.Request");
  } else {
    LinkEmitter emitter(segment, link, request.seq(), patience);
    current = &emitter;
    reply = handle_request(handler, request);
    current = nullptr;
    stop = request.has_shutdown() && !reply.has_error();
  }
  reply.set_seq(request.seq());
  if (reply.has_error() && reply.error().message().find("__garbage__") != std::string::npos) {
    // Fault injection (tests only): a reply that is not a message.
    static const char garbage[] = "\xff\xfe not a protobuf message";
    const std::uint32_t at = link.reply.seq.load(std::memory_order_relaxed);
    if (shm::wait_room(link.reply, std::chrono::steady_clock::now() + patience, shm::SpinPolicy{}, {})) {
      std::memcpy(segment.frame(link.reply, at), garbage, sizeof garbage - 1);
      shm::publish(segment, link.reply, sizeof garbage - 1);
    }
    return true;
  }
  (void)write_reply(segment, link, reply, std::chrono::steady_clock::now() + patience,
                    [&segment] { return coordinator_alive(segment); });
  return !stop;
}

}  // namespace

Emitter* current_emitter() { return current; }

bool after_reply(std::function<void()> work) {
  if (!pending_work) return false;
  *pending_work = std::move(work);
  return true;
}

namespace {

// Transport shm: serves every link of `segment` until Shutdown or the idle timeout; the sockets in
// between (strangers' Hellos are refused there, as before).
ServeResult serve_shared(shm::Segment& segment, zmq::socket_t& socket, const Handler& handler,
                         std::chrono::milliseconds idle_timeout, const std::function<zmq::socket_t*()>& extra) {
  shm::SegmentHeader& header = segment.header();
  auto idle_end = std::chrono::steady_clock::now() + idle_timeout;
  const shm::SpinPolicy policy;  // adapts from wait to wait
  std::optional<ServeResult> from_sockets;
  const auto between_waits = [&] {
    bool any = false;
    from_sockets = serve_sockets(socket, handler, std::chrono::milliseconds(0), extra, &any);
    // The coordinator that made the segment is gone (a module it connected to, which no parent-death
    // signal ends): end the session as after the idle timeout.
    if (!from_sockets && !coordinator_alive(segment)) from_sockets = ServeResult::idle_timeout;
    return !from_sockets;  // the sockets ended the session: stop waiting
  };
  for (;;) {
    const std::uint32_t bell = header.doorbell.load(std::memory_order_acquire);
    bool served = false;
    for (int i = 0; i < segment.links(); ++i) {
      // Every request not yet taken, even one that came before this loop began (the coordinator sends
      // Init as soon as the Hello is answered).
      shm::LinkHeader& link = header.link[i];
      if (link.request.seq.load(std::memory_order_acquire) == link.request.read.load(std::memory_order_relaxed)) continue;
      served = true;
      if (!serve_frame(segment, link, handler, idle_timeout)) return ServeResult::shutdown;
    }
    if (served) {
      idle_end = std::chrono::steady_clock::now() + idle_timeout;
      continue;
    }
    if (!shm::wait_change(header.doorbell, header.doorbell_sleepers, bell, idle_end, policy, between_waits)) {
      return from_sockets ? *from_sockets : ServeResult::idle_timeout;
    }
  }
}

}  // namespace

ServeResult serve(zmq::socket_t& socket, const Handler& handler, std::chrono::milliseconds idle_timeout,
                  const std::function<zmq::socket_t*()>& extra, const std::function<shm::Segment*()>& shared) {
  for (;;) {
    if (shm::Segment* segment = shared ? shared() : nullptr) return serve_shared(*segment, socket, handler, idle_timeout, extra);
    bool any = false;
    if (auto end = serve_sockets(socket, handler, idle_timeout, extra, &any)) return *end;
    if (!any) return ServeResult::idle_timeout;
  }
}

}  // namespace stagger::wire

namespace stagger::wire {

ErrorReply::Code wire_code(stagger::ErrorCode code) {
  switch (code) {
    case stagger::ErrorCode::bad_scene: return ErrorReply::BAD_SCENE;
    case stagger::ErrorCode::bad_message: return ErrorReply::BAD_MESSAGE;
    case stagger::ErrorCode::handshake: return ErrorReply::HANDSHAKE;
    case stagger::ErrorCode::timeout: return ErrorReply::TIMEOUT;
    case stagger::ErrorCode::peer_failed: return ErrorReply::PEER_FAILED;
    case stagger::ErrorCode::solver_failed: return ErrorReply::SOLVER_FAILED;
    case stagger::ErrorCode::io: return ErrorReply::IO;
    case stagger::ErrorCode::not_implemented: return ErrorReply::NOT_IMPLEMENTED;
    case stagger::ErrorCode::interrupted: return ErrorReply::UNSPECIFIED;  // the coordinator's own
  }
  return ErrorReply::UNSPECIFIED;
}

stagger::ErrorCode code_of(ErrorReply::Code code) {
  switch (code) {
    case ErrorReply::BAD_SCENE: return stagger::ErrorCode::bad_scene;
    case ErrorReply::BAD_MESSAGE: return stagger::ErrorCode::bad_message;
    case ErrorReply::HANDSHAKE: return stagger::ErrorCode::handshake;
    case ErrorReply::TIMEOUT: return stagger::ErrorCode::timeout;
    case ErrorReply::SOLVER_FAILED: return stagger::ErrorCode::solver_failed;
    case ErrorReply::IO: return stagger::ErrorCode::io;
    case ErrorReply::NOT_IMPLEMENTED: return stagger::ErrorCode::not_implemented;
    default: return stagger::ErrorCode::peer_failed;  // a peer's failure of no known kind
  }
}

std::string hex_digest(std::uint64_t digest) {
  char text[19];
  std::snprintf(text, sizeof text, "0x%016llx", static_cast<unsigned long long>(digest));
  return text;
}

std::shared_ptr<shm::Segment> open_module_segment(const std::string& name, std::uint64_t token, const std::string& role,
                                                  const std::string& field, bool server) {
  try {
    auto segment = std::make_shared<shm::Segment>(shm::Segment::open(name, token));
    if (server) segment->header().server_pid = ::getpid();
    return segment;
  } catch (const Error& e) {
    throw Error(ErrorCode::handshake, role + " module: " + field + ": " + e.what());
  }
}

HelloReply answer_hello(const Hello& hello, const std::string& role, std::uint64_t scene_digest, int n, int m) {
  auto fail = [&](const std::string& what) { throw Error(ErrorCode::handshake, role + " module: " + what); };
  if (hello.protocol_version() != kProtocolVersion) {
    fail("Hello.protocol_version is " + std::to_string(hello.protocol_version()) + ", this module speaks " +
         std::to_string(kProtocolVersion));
  }
  if (hello.expected_role() != role) fail("Hello.expected_role is '" + hello.expected_role() + "', this is the " + role + " module");
  if (hello.scene_digest() != scene_digest) {
    fail("scene digest differs: Hello.scene_digest is " + hex_digest(hello.scene_digest()) +
         ", the scene this module loaded has " + hex_digest(scene_digest) + ": not the same scene");
  }
  if (hello.n() != n) fail("Hello.n is " + std::to_string(hello.n()) + ", the scene has " + std::to_string(n));
  if (hello.m() != m) fail("Hello.m is " + std::to_string(hello.m()) + ", the scene has " + std::to_string(m));
  if (!(hello.h() > 0.0)) fail("Hello.h must be > 0, got " + std::to_string(hello.h()));
  HelloReply reply;
  reply.set_protocol_version(kProtocolVersion);
  reply.set_role(role);
  reply.set_scene_digest(scene_digest);
  reply.set_n(n);
  reply.set_m(m);
  reply.set_pid(static_cast<std::int64_t>(::getpid()));
  return reply;
}

}  // namespace stagger::wire
