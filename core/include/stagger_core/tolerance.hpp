// Accuracy on demand (docs/method.md 5.11): the constraint solver's eps, pass tolerance and pass limit
// chosen from the error tolerance asked (rtol, atol) and the scene, for runs with error-controlled steps.
#pragma once

#include <string>

#include <Eigen/Core>

#include "stagger_core/model.hpp"

namespace stagger::core {

/// Above this estimate of cond(S) at the start, S counts as singular and eps stays > 0.
inline constexpr double kRegularConditionMax = 1e8;

struct ToleranceChoice {
  double eps = 0.0;
  double tol = 0.0;
  int max_passes = 0;
  double cond_s0 = 0.0;  // the estimate of cond(S) = B M^-1 B^T at the initial state (inf: singular)
  std::string eps_reason, tol_reason;  // in words, for summary.json
};

/// The choice for the staggered family of constraint solvers (their eps enters only the lambda equation
/// eps lambda' = B v, so eps = 0 is the exact velocity constraint):
///   eps = rtol delta0^2 sigma_max(S(q0)), delta0 = h0 / 2, S with the rows active at the start and with
///         every row of the scene (those an event may add), the worse: the regularization changes the
///         iteration matrix eps I + delta0^2 S by rtol of its norm at the first step. Not 0 where S is
///         regular at t0: S may turn singular later (fourbar:N's singular positions stall eps = 0);
///   tol = max(1e-3 min(rtol, atol), 1e-13): the passes stop far below the local error allowed;
///   max_passes = 30 (a step whose passes do not converge is retaken smaller).
/// h0: the first step (s). For m > kDenseMaxRows the condition is the ratio of the largest to the
/// smallest pivot of the sparse LDL^T of S, a cheaper estimate of the same.
ToleranceChoice choose_for_tolerance(const scene_model::Model& model, const Eigen::VectorXd& q0, double t0,
                                     double rtol, double atol, double h0);

}  // namespace stagger::core
