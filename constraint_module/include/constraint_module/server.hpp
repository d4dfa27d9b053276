// The constraint module's request handling (the transport edge).
#pragma once

#include <chrono>
#include <string>

#include <zmq.hpp>

#include "stagger/channel.hpp"

namespace stagger::constraint {

/// The module's request handler for the scene file `scene_path`, for transport "direct".
wire::Handler make_handler(const std::string& scene_path);

/// Serves the constraint module on `endpoint` for the scene file `scene_path` until Shutdown or
/// `idle_timeout` without a request. Returns 0 on Shutdown.
int run_server(zmq::context_t& ctx, const std::string& endpoint, bool bind, const std::string& scene_path,
               std::chrono::milliseconds idle_timeout);

}  // namespace stagger::constraint
