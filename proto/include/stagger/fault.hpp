// Fault injection for the fault tests: STAGGER_FAULT_INJECT="ROLE:ACTION:STEP" makes the process
// with that role (dynamics, constraint, coordinator) act when it reaches STEP: kill (SIGKILL
// itself), stop (SIGSTOP itself: it hangs), exit (exit status 42), garbage (reply with bytes that
// are not a message). Unset in normal use; read once at start.
#pragma once

#include <cstdint>
#include <string>

#include "stagger/channel.hpp"

namespace stagger::fault {

/// Wraps a module's handler: the fault fires on the first Predict or Pass of the step.
wire::Handler wrap(const std::string& role, wire::Handler handler);

/// True when STAGGER_FAULT_INJECT names `role` (only then is a wrapper worth installing).
bool armed(const std::string& role);

/// Acts if the fault is `role`'s and `step` is its step.
void at_step(const std::string& role, std::int64_t step);

/// True when the fault for `role` is "garbage" at `step` (the serve loop then sends junk).
bool garbage_at(const std::string& role, std::int64_t step);

}  // namespace stagger::fault
