// The peer a user would pick instead: SUNDIALS IDA (variable order BDF, dense direct solver) on
// the stabilized index-2 (GGL, Gear-Gupta-Leimkuhler) form of the same scene, through the same
// shared model:
//   q' = v - M^-1 B_h^T mu,   v' = M^-1 (Q - B^T lambda),   B v + dPhi/dt = 0,   Phi_h(q, t) = 0
// (B_h, Phi_h: the holonomic rows; nonholonomic rows only at velocity level). rtol = atol; the
// algebraic variables lambda, mu are excluded from the error test (IDASetSuppressAlg).
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "scene_io/scene.hpp"

namespace stagger::ida_peer {

struct Result {
  std::string status = "ok";
  std::int64_t steps = 0;                  // IDA's internal steps
  double newton_iterations_per_step = 0;
  double wall_time_s = 0;                  // IDAInit to the end, without reading the scene
  double max_constraint_violation = 0;     // max abs Phi at the output times (every 0.01 s)
  std::optional<double> max_energy_drift;  // conservative scenes
  std::optional<double> trajectory_error_max, trajectory_error_end;  // against `reference`, q only
};

/// Runs the scene to `end_time` (default: the scene's) at rtol = atol = `rtol`. Scenes with
/// events are refused (status says so).
Result run_ida_ggl(const scene_model::LoadedScene& scene, double rtol, std::optional<double> end_time,
                   const std::string& reference);

}  // namespace stagger::ida_peer
