// What both module executables do with their Session: build the Session (it loads its scene),
// wrap its handler (fault injection for the tests), and serve it. Knows nothing of scenes.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <utility>

#include <zmq.hpp>

#include "stagger/channel.hpp"
#include "stagger/fault.hpp"

namespace stagger::wire {

/// Session(scene_path, ctx, security) and its handler; ctx null for transport direct,
/// security null without CURVE.
template <class Session>
std::pair<std::shared_ptr<Session>, Handler> make_session(const std::string& role, const std::string& scene_path,
                                                          zmq::context_t* ctx,
                                                          std::shared_ptr<ModuleSecurity> security = {}) {
  auto session = std::make_shared<Session>(scene_path, ctx, std::move(security));
  Handler handler = fault::wrap(role, [session](const Request& r) { return session->handle(r); });
  return {std::move(session), std::move(handler)};
}

/// The in-place handler of a Session for transport direct (Session::handle_into). No fault
/// injection here: the faults of the tests are those of processes.
template <class Session>
InPlaceHandler make_direct_handler(const std::string& role, const std::string& scene_path) {
  auto session = make_session<Session>(role, scene_path, nullptr).first;
  return [session](const Request& request, Reply& reply) { session->handle_into(request, reply); };
}

/// Serves a Session on `endpoint` until Shutdown (0) or the idle timeout (3). `extra` returns a
/// second socket of the session to serve too (the dynamics module's pass link), or null;
/// Session::segment() its shared-memory segment once a Hello opened one (transport shm), or null.
template <class Session>
int serve_session(const std::string& role, zmq::context_t& ctx, const ServeOptions& options,
                  const std::function<zmq::socket_t*(Session&)>& extra = {}) {
  auto [session, ungated] = make_session<Session>(role, options.scene_path, &ctx, options.security);
  const Handler handler = gate_sessions(std::move(ungated), role);  // one session at a time, on both sockets
  zmq::socket_t socket = open_server_socket(ctx, options.endpoint, options.bind, options.security.get(), kModuleDomain,
                                            session->max_message_bytes());
  std::function<zmq::socket_t*()> second;
  if (extra) second = [session = session, extra] { return extra(*session); };
  const std::function<shm::Segment*()> shared = [session = session] { return session->segment(); };
  return serve(socket, handler, options.idle_timeout, second, shared) == ServeResult::shutdown ? 0 : 3;
}

}  // namespace stagger::wire
