// The built-in modules for transports inproc (threads) and direct (calls). For programs that link
// the module libraries (dynamics, constraint) besides the coordinator: the coordinator executable,
// the sweep tool and the benchmarks. The coordinator library itself does not depend on them.
#pragma once

#include "constraint_module/server.hpp"
#include "coordinator/run.hpp"
#include "dynamics_module/server.hpp"

namespace stagger::coordinator {

inline void use_builtin_modules(RunOptions& options) {
  options.inproc_dynamics = dynamics::run_server;
  options.inproc_constraint = constraint::run_server;
  options.direct_dynamics = dynamics::make_direct_handler;
  options.direct_constraint = constraint::make_direct_handler;
}

}  // namespace stagger::coordinator
