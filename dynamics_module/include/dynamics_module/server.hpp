// The dynamics module's request handling (the transport edge).
#pragma once

#include <chrono>
#include <string>

#include <zmq.hpp>

#include "stagger/channel.hpp"

namespace stagger::dynamics {

/// The module's request handler for the scene file `scene_path`, for transport "direct".
wire::Handler make_handler(const std::string& scene_path);

/// The same as an in-place handler (transport direct: a pass reuses the reply's storage).
wire::InPlaceHandler make_direct_handler(const std::string& scene_path);

/// Serves the dynamics module as `options` say until Shutdown (returns 0) or the idle timeout (3).
int run_server(zmq::context_t& ctx, const wire::ServeOptions& options);

}  // namespace stagger::dynamics
