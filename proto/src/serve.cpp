#include <unistd.h>

#include <exception>

#include "stagger/channel.hpp"
#include "stagger_core/error.hpp"

namespace stagger::wire {

zmq::socket_t open_server_socket(zmq::context_t& ctx, const std::string& endpoint, bool bind,
                                 const ModuleSecurity* security, const std::string& domain) {
  zmq::socket_t socket(ctx, zmq::socket_type::rep);
  socket.set(zmq::sockopt::linger, 0);
  socket.set(zmq::sockopt::sndtimeo, 5000);
  if (!is_private_endpoint(endpoint) && !(bind && security)) {
    throw Error(ErrorCode::handshake,
                std::string(bind ? "refusing to listen on " : "refusing to connect in the clear to ") + endpoint +
                    ": off loopback a module listens only with CURVE (--bind --curve-key FILE --curve-clients "
                    "FILE|DIR; stagger_keygen makes keys), or use tcp://127.0.0.1 or ipc://");
  }
  if (security) make_curve_server(socket, security->key, domain);
  if (bind) {
    socket.bind(endpoint);
  } else {
    socket.connect(endpoint);
  }
  return socket;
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
    reply.mutable_error()->set_code(std::string(to_string(e.code())));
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
    *shutdown = request.has_shutdown();
  }
  reply.set_seq(request.seq());
  // Fault injection (tests only): a reply that is not a message.
  if (reply.has_error() && reply.error().message().find("__garbage__") != std::string::npos) {
    return std::string("\xff\xfe not a protobuf message", 26);
  }
  return reply.SerializeAsString();
}

ServeResult serve(zmq::socket_t& socket, const Handler& handler, std::chrono::milliseconds idle_timeout,
                  const std::function<zmq::socket_t*()>& extra) {
  for (;;) {
    zmq::socket_t* second = extra ? extra() : nullptr;
    zmq::pollitem_t items[2] = {{socket.handle(), 0, ZMQ_POLLIN, 0}, {second ? second->handle() : nullptr, 0, ZMQ_POLLIN, 0}};
    if (zmq::poll(items, second ? 2 : 1, idle_timeout) == 0) return ServeResult::idle_timeout;
    for (int i = 0; i < (second ? 2 : 1); ++i) {
      if (!(items[i].revents & ZMQ_POLLIN)) continue;
      zmq::socket_t& s = i == 0 ? socket : *second;
      zmq::message_t in;
      if (!s.recv(in, zmq::recv_flags::dontwait)) continue;
      bool stop = false;
      const std::string out = handle_bytes(handler, in.data(), in.size(), &stop);
      if (!s.send(zmq::buffer(out), zmq::send_flags::none)) return ServeResult::idle_timeout;
      if (stop) return ServeResult::shutdown;
    }
  }
}

}  // namespace stagger::wire

namespace stagger::wire {

HelloReply answer_hello(const Hello& hello, const std::string& role, std::uint64_t scene_digest, int n, int m) {
  auto fail = [&](const std::string& what) { throw Error(ErrorCode::handshake, role + " module: " + what); };
  if (hello.protocol_version() != kProtocolVersion) {
    fail("Hello.protocol_version is " + std::to_string(hello.protocol_version()) + ", this module speaks " +
         std::to_string(kProtocolVersion));
  }
  if (hello.expected_role() != role) fail("Hello.expected_role is '" + hello.expected_role() + "', this is the " + role + " module");
  if (hello.scene_digest() != scene_digest) {
    fail("Hello.scene_digest differs from the digest of the scene this module loaded: not the same scene");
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
