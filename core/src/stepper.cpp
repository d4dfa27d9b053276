// The staggering algorithm: see stepper.hpp and docs/method.md section 4.
#include "stagger_core/stepper.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/LU>

namespace stagger::core {

namespace {

Eigen::VectorXd stack(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  Eigen::VectorXd x(a.size() + b.size());
  x << a, b;
  return x;
}

}  // namespace

Stepper::Stepper(const scene_model::Model& model, DynamicsPort& dynamics, ConstraintPort& constraint,
                 StepperSettings settings)
    : model_(model), dynamics_(dynamics), constraint_(constraint), settings_(settings) {}

void Stepper::step(std::int64_t k, double t, double h, StepResult& out) {
  h_ = h;
  out.passes = 0;
  out.cond_s = 0.0;
  out.converged = settings_.max_passes <= 1;
  if (settings_.newton) newton(k, t, out);
  else fixed_point(k, t, out);
  // The commit in the constraint solver; the dynamics module's part rides on the next predict.
  constraint_.commit(k, t, h_, out.q, out.v, out.commit);
  pending_ = out.commit;
  has_pending_ = true;
}

void Stepper::rollback(std::int64_t k) {
  constraint_.rollback(k);
  has_pending_ = false;
}

void Stepper::flush() {
  if (!has_pending_) return;
  dynamics_.commit(pending_);
  has_pending_ = false;
}

const PassPoint& Stepper::pass(std::int64_t k, double t, const PassPoint& at, StepResult& out) {
  const PassForce& force = constraint_.pass(k, t, h_, at);
  out.cond_s = std::max(out.cond_s, force.cond_s);
  const PassPoint& next = dynamics_.apply(force.f);
  out.q = next.q;
  out.v = next.v;
  model_.phi_into(out.q, out.v, t, out.phi);
  out.lambda = force.lambda;
  return next;
}

// Block Gauss-Seidel between the two solvers (METHOD.md section 1, step 5).
void Stepper::fixed_point(std::int64_t k, double t, StepResult& out) {
  const PassPoint* at = &dynamics_.predict(k, t, h_, settings_.predictor, pending());
  out.q_predicted = at->q;
  has_pending_ = false;
  model_.phi_into(at->q, at->v, t, phi_prev_);
  for (;;) {
    ++out.passes;
    at = &pass(k, t, *at, out);
    const bool small = (out.phi - phi_prev_).lpNorm<Eigen::Infinity>() <= settings_.tol;
    if (out.passes >= settings_.max_passes) {
      if (out.passes > 1) out.converged = small;
      return;
    }
    if (small) {
      out.converged = true;
      return;
    }
    phi_prev_.swap(out.phi);  // the next pass writes out.phi anew
  }
}

// Newton on the coupled system in the unknowns x = (qh, vh) of the pass point: one pass maps x to
// G(x) (constraint solver at x, then the dynamics with its force), the fixed point iterates
// x <- G(x); Newton solves G(x) - x = 0 with a forward-difference Jacobian (2n passes from trial
// points, each evaluate + pass + apply). A "pass" counts one Newton iteration.
void Stepper::newton(std::int64_t k, double t, StepResult& out) {
  const int n = model_.n();
  PassPoint at = dynamics_.predict(k, t, h_, settings_.predictor, pending());
  out.q_predicted = at.q;
  has_pending_ = false;
  phi_prev_ = model_.phi(at.q, at.v, t);
  Eigen::VectorXd x = stack(at.q, at.v);
  for (;;) {
    ++out.passes;
    pass(k, t, at, out);
    const Eigen::VectorXd r = stack(out.q, out.v) - x;
    const bool small = (out.phi - phi_prev_).lpNorm<Eigen::Infinity>() <= settings_.tol;
    if (small || out.passes >= settings_.max_passes) {
      out.converged = small || settings_.max_passes == 1;
      return;  // the two solvers hold the pass just made: it is committed
    }
    Eigen::MatrixXd J(2 * n, 2 * n);
    for (int j = 0; j < 2 * n; ++j) {
      const double d = 1e-7 * (1.0 + std::abs(x[j]));
      Eigen::VectorXd xj = x;
      xj[j] += d;
      const PassPoint& trial = dynamics_.evaluate(xj.head(n), xj.tail(n));
      const PassForce& force = constraint_.pass(k, t, h_, trial);
      out.cond_s = std::max(out.cond_s, force.cond_s);
      const PassPoint& next = dynamics_.apply(force.f);
      J.col(j) = (stack(next.q, next.v) - xj - r) / d;
    }
    x -= J.fullPivLu().solve(r);
    phi_prev_ = model_.phi(x.head(n), x.tail(n), t);
    at = dynamics_.evaluate(x.head(n), x.tail(n));
  }
}

}  // namespace stagger::core
