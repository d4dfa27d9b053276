// The coordinator's module links: CURVE setup, the pass-link endpoint, and the calls.
#include "module_link.hpp"

#include <signal.h>

#include <filesystem>
#include <string_view>

#include "stagger_core/error.hpp"
#include "stagger/security.hpp"

namespace stagger::coordinator {

namespace fs = std::filesystem;

void throw_if_interrupted() {
  const int signal = interrupt_signal();
  if (signal == 0) return;
  const char* name = signal == SIGINT ? "SIGINT" : signal == SIGTERM ? "SIGTERM" : signal == SIGHUP ? "SIGHUP" : "a signal";
  throw Error(ErrorCode::interrupted, std::string("stopped by ") + name);
}

std::string self_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : exe.parent_path().string();
}

std::vector<std::string> endpoint_list(const std::string& list) {
  std::vector<std::string> out;
  std::size_t from = 0;
  for (;;) {
    const std::size_t comma = list.find(',', from);
    out.push_back(list.substr(from, comma == std::string::npos ? std::string::npos : comma - from));
    if (comma == std::string::npos) return out;
    from = comma + 1;
  }
}

CurveSetup resolve_curve(const RunOptions& options) {
  const bool connect = !options.dynamics_endpoint.empty() || !options.constraint_endpoint.empty();
  const bool keys = !options.curve_key.empty() || !options.dynamics_public_key.empty() ||
                    !options.constraint_public_key.empty();
  if (keys && !connect) {
    throw Error(ErrorCode::bad_scene,
                "--curve-key, --dynamics-public-key and --constraint-public-key are for modules the coordinator "
                "connects to (--dynamics-endpoint, --constraint-endpoint); the modules it starts use private endpoints");
  }
  const std::vector<std::string> dynamics = endpoint_list(options.dynamics_endpoint);
  CurveSetup setup;
  if (keys) {
    if (options.curve_key.empty() || options.dynamics_public_key.empty() || options.constraint_public_key.empty()) {
      throw Error(ErrorCode::bad_scene, "CURVE needs all three of --curve-key, --dynamics-public-key and --constraint-public-key");
    }
    const std::vector<std::string> public_keys = endpoint_list(options.dynamics_public_key);
    if (public_keys.size() != 1 && public_keys.size() != dynamics.size()) {
      throw Error(ErrorCode::bad_scene, "--dynamics-public-key: " + std::to_string(public_keys.size()) + " key files for " +
                                            std::to_string(dynamics.size()) +
                                            " --dynamics-endpoint endpoints (one for all, or one for each)");
    }
    const wire::CurveKeyPair own = wire::read_key_pair(options.curve_key);
    setup.dynamics = wire::CurveClient{own, wire::read_public_key(public_keys[0])};
    for (std::size_t i = 1; i < dynamics.size(); ++i) {
      setup.more_dynamics.push_back(
          wire::CurveClient{own, wire::read_public_key(public_keys[public_keys.size() == 1 ? 0 : i])});
    }
    setup.constraint = wire::CurveClient{own, wire::read_public_key(options.constraint_public_key)};
    return setup;
  }
  std::vector<std::string> endpoints = options.dynamics_endpoint.empty() ? std::vector<std::string>{} : dynamics;
  endpoints.push_back(options.constraint_endpoint);
  for (const std::string& endpoint : endpoints) {
    if (!endpoint.empty() && !wire::is_private_endpoint(endpoint)) {
      throw Error(ErrorCode::handshake, "refusing to connect in the clear to " + endpoint +
                                            ": off loopback the coordinator talks to modules only with CURVE "
                                            "(--curve-key, --dynamics-public-key, --constraint-public-key)");
    }
  }
  setup.more_dynamics.assign(dynamics.size() - 1, std::nullopt);
  return setup;
}

std::string pass_endpoint_beside(const std::string& endpoint) {
  if (endpoint.rfind("ipc://", 0) == 0) return endpoint + "-pass";
  if (endpoint.rfind("tcp://", 0) == 0) {
    const auto colon = endpoint.rfind(':');
    if (colon <= 6) return {};
    std::string host = endpoint.substr(6, colon - 6);
    if (const auto semicolon = host.rfind(';'); semicolon != std::string::npos) host = host.substr(semicolon + 1);
    if (host == "localhost") host = "127.0.0.1";  // libzmq binds addresses and interfaces, not names
    return "tcp://" + host + ":*";
  }
  return {};
}

namespace {

// Runs `io` (a call on the client); a failure (a dead process named by the liveness check, a reply that does
// not parse) is rethrown saying during what, at which step and t.
template <class Io>
bool during(const char* what, std::int64_t step, double t, Io io) {
  try {
    return io();
  } catch (const Error& e) {
    throw Error(e.code(), std::string(e.what()) + " during " + what, step, t);
  }
}

}  // namespace

void ModuleLink::call_into(wire::Request& request, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
               std::int64_t step, double t) {
  const bool answered = during(what, step, t, [&] { return client_->call_into(request, reply); });
  if (answered) note(request, reply, step);
  check_reply(answered, reply, expected, what, step, t);
}

void ModuleLink::send(wire::Request& request, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
                      std::int64_t step, double t) {
  const bool sent = during(what, step, t, [&] { return client_->send(request, reply); });
  if (!sent) check_reply(false, reply, expected, what, step, t);  // the timeout, named
}

void ModuleLink::receive(const wire::Request& request, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
                         std::int64_t step, double t) {
  const bool answered = during(what, step, t, [&] { return client_->receive(request, reply); });
  if (answered) note(request, reply, step);
  check_reply(answered, reply, expected, what, step, t);
}

void ModuleLink::note(const wire::Request& request, const wire::Reply& reply, std::int64_t step) {
  if (recorder_) recorder_->write(role_, request, reply);
  if (trace_) {
    wire::Request req = request;
    wire::Reply rep = reply;
    req.clear_seq();
    rep.clear_seq();
    const auto* req_field = wire::Request::descriptor()->FindFieldByNumber(static_cast<int>(request.body_case()));
    const auto* rep_field = wire::Reply::descriptor()->FindFieldByNumber(static_cast<int>(reply.body_case()));
    std::fprintf(trace_, "%s,%lld,%s,%zu,%s,%zu\n", role_.c_str(), static_cast<long long>(step),
                 req_field ? req_field->name().c_str() : "?", req.ByteSizeLong(),
                 rep_field ? rep_field->name().c_str() : "?", rep.ByteSizeLong());
  }
}

void ModuleLink::receive_into(std::uint64_t seq, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
                              std::int64_t step, double t) {
  const bool answered = during(what, step, t, [&] { return client_->receive_into(seq, reply); });
  check_reply(answered, reply, expected, what, step, t);
}

void ModuleLink::check_reply(bool answered, const wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
                             std::int64_t step, double t) {
  if (!answered) {
    if (child_) child_->require_alive();
    throw Error(ErrorCode::timeout, describe() + " did not answer " + what + " within " +
                                        std::to_string(timeout_.count()) + " ms", step, t);
  }
  if (reply.has_error()) {
    // The module's message already says the step and t where it knows them. Its own failures keep
    // their kind; any other failure of a module is the peer's (peer_failed), at Hello a handshake.
    const wire::ErrorReply& error = reply.error();
    const ErrorCode reported = wire::code_of(error.code());
    const bool kept = reported == ErrorCode::solver_failed || reported == ErrorCode::bad_message || reported == ErrorCode::timeout;
    const ErrorCode c = std::string_view(what) == "Hello" ? ErrorCode::handshake : kept ? reported : ErrorCode::peer_failed;
    if (error.origin() == "dynamics" && role_ != "dynamics" && peer_) {
      // A process of ours that ended: how it did (the constraint module may see it first, over shm).
      if (peer_->child_) {
        if (auto how = peer_->child_->ended()) {
          throw Error(ErrorCode::peer_failed, peer_->describe() + " " + *how + " during " + what, step, t);
        }
      }
      // From the dynamics module behind the pass link: name it, with its pid.
      throw Error(c, peer_->describe() + " " + error.message() + " (reported by the " + describe() + ")");
    }
    throw Error(c, describe() + " refused " + what + ": " + error.message());
  }
  if (reply.body_case() != expected) {
    throw Error(ErrorCode::bad_message, describe() + " answered " + what + " with the wrong message type (field " +
                                            std::to_string(static_cast<int>(reply.body_case())) + ")", step, t);
  }
}

void ModuleLink::shutdown() {
  if (client_) {
    wire::Request request;
    request.mutable_shutdown();
    try {
      (void)client_->call(request);
    } catch (const std::exception&) {
      // the module is gone already: nothing to shut down
    }
  }
  if (child_) child_->stop(std::chrono::milliseconds(2000));
}

}  // namespace stagger::coordinator
