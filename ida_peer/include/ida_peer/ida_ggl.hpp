// The peer a user would pick instead: SUNDIALS IDA (variable order BDF, dense direct solver) on
// the stabilized index-2 (GGL, Gear-Gupta-Leimkuhler) form of the same scene, through the same
// shared model. y = (q, v, lambda, mu) (n, n, m, mh):
//   q' = v - M^-1 B_h^T mu,   v' = M^-1 (Q - B^T lambda),   B v + dPhi/dt = 0,   Phi_h(q, t) = 0
// (B_h, Phi_h: the holonomic rows, mh of them; nonholonomic rows only at velocity level, Phi = A v = 0).
// rtol = atol on q and v; lambda and mu are left out of IDA's error test (IDASetSuppressAlg).
//
// What IDA is given (issue 10; docs/decisions.md 30):
// - Consistent initial values: y = (q0, v0, lambda0, 0), y' = (v0, a0, lambda0', 0), with a0 and lambda0
//   from the index-1 system [M B^T; B 0][a; lambda] = [Q; -g] (scene_model::consistent_initial_state) and
//   lambda0' by a central difference of that system along the motion. IDACalcIC cannot do this here: in
//   index 2 the constraint rows depend on neither lambda nor v', so its Jacobian is singular.
// - Error weights of its own (IDAWFtolerances): 1/(rtol |y_i| + atol) for q and v; lambda and mu weighted
//   by the change they make in v and q over the step h about to be taken, w_lambda_i = h max_j
//   |M^-1 B^T|_ji w_v_j, w_mu_i = h max_j |M^-1 B_h^T|_ji w_q_j. Only IDA's Newton test sees them. With
//   1/(rtol |y_i| + atol) there (as before), the test asked lambda and mu for a precision rounding cannot
//   give at small h: in index 2 a multiplier is fixed by the constraint rows through a factor 1/h, so its
//   rounding error is about eps_mach |v| / h, against rtol |lambda| + atol; mu is 0, so against atol alone.
//   At rtol 1e-10 on the crank every Newton iteration stalled there, IDA cut h by 4 per failure down to
//   1e-69 and stopped at t = 0 with IDA_CONV_FAIL (-4).
// - Newton coefficient 0.033 (IDASetNonlinConvCoef; IDA's default 0.33): weighted as above, the Newton
//   test measures the error it leaves in q and v; a third of the tolerance is noise in the high-order
//   differences IDA picks its order and step from (the crank at rtol 1e-9 ran at order 3-4 in 23 % of the
//   output intervals and took 1.8 x the steps).
// - An initial step from the scene: the first step is backward Euler, so h0 makes its local error
//   h0^2/2 |y''| half the tolerance, with y'' = (a0, a0') weighted as q and v (at most 0.01 s).
// - The iteration matrix dF/dy + cj dF/dy': exact in the columns of lambda and mu, in the v-columns of
//   the kinematic rows and in cj; central differences only for Q(q, v), B(q)^T lambda and B(q) v.
//
// Events (the scene's `events`, as the engine's EventMonitor defines them): one IDA root function per
// unfired event, the relative angle q[ib] - q[ia] - value. At a root t_e (IDA's root: the first point
// past the crossing, to about 1e-13 s), with q, v interpolated there:
//  1. EventMonitor::update(q before, q(t_e), model) fires the events whose angle changed sign and switches
//     the model's active rows and forces (Model::set_active); they must be the roots IDA reported.
//  2. q is projected onto Phi_h = 0 of the new rows (Gauss-Newton in the metric of M, min-norm where S
//     is singular), then v onto B v + dPhi/dt = 0 of all new rows by v+ = v- - M^-1 B^T S^-1 (B v- +
//     dPhi/dt): a perfectly plastic impact, M (v+ - v-) = -B^T p (the engine instead starts the new row's
//     multiplier at 0 and its penalty law stops the joint over the next steps, docs/decisions.md 11).
//  3. a, lambda (and lambda') from the index-1 system on the new rows, mu = 0, as at t = 0.
//  4. IDA is freed and made again at the new size 2n + m + mh, from t_e, with the remaining roots.
// Energy is not checked for scenes with events (a lock is an impact).
//
// Not handled: dependent active rows (rank B < m, pendulum_redundant; three_link_deploy_b once a lock
// makes S singular). The GGL iteration matrix is singular there, so the run stops with a status
// "refused: ... rank ... at t = ..." instead of IDA failing step after step.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "scene_io/scene.hpp"

namespace stagger::ida_peer {

struct EventRecord {
  std::string name;  // as EventMonitor names it
  double t = 0;      // s, the root IDA located
};

struct Result {
  std::string status = "ok";
  std::int64_t steps = 0;                  // IDA's internal steps, over every segment between events
  std::int64_t failed_steps = 0;           // steps IDA retook: error test and Newton convergence failures
  double newton_iterations_per_step = 0;
  double wall_time_s = 0;                  // from the first IDA set-up to the end, without reading the scene
  double max_constraint_violation = 0;     // max abs Phi at the output times (every 0.01 s)
  std::optional<double> max_energy_drift;  // conservative scenes
  std::optional<double> trajectory_error_max, trajectory_error_end;  // against `reference`, q only
  std::vector<EventRecord> events;         // in the order they fired
};

/// Runs the scene to `end_time` (default: the scene's) at rtol = atol = `rtol`, with its events.
/// With `trajectory` a path, writes t, q (n) and v (n) at t = 0 and every output time (0.01 s), named
/// as the scene names them (%.15e): the CSV format of tests/reference/ (a reference for `sweep`).
/// A failure of IDA is in `status` (its message, flag and t). Throws std::invalid_argument for
/// rtol <= 0 or not finite, stagger::Error(bad_scene) for a reference that cannot be read,
/// stagger::Error(io) for a trajectory that cannot be written.
Result run_ida_ggl(const scene_model::LoadedScene& scene, double rtol, std::optional<double> end_time,
                   const std::string& reference, const std::string& trajectory = {});

}  // namespace stagger::ida_peer
