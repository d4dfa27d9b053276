// The staggering algorithm (METHOD.md section 1, docs/method.md section 4), once: the predictor, the
// pass loop between the dynamics and the constraint solver (block Gauss-Seidel, or Newton on the
// pass point), the convergence test and the commit. It works against two ports and knows nothing
// of how they are reached: the coordinator's ports are sockets or calls to the two modules, the
// constraint module's pass link has the constraint solver at hand and the dynamics module behind
// a socket, the unit tests have fakes.
//
// Per step k (to t = t_k, of size h = t_k - t_{k-1}; all vectors at time level n+1, iterate (j)):
//   point^(0)   = dynamics.predict(k, t, h, predictor, previous commit)
//   pass j:     (lambda^(j), f^(j)) = constraint.pass(point^(j-1)),  point^(j) = dynamics.apply(f^(j))
//   converged   when max_i |Phi_i(q^(j), v^(j)) - Phi_i(q^(j-1), v^(j-1))| <= tol (fixed point), or after
//               max_passes passes (not converged, unless max_passes = 1: a one-pass scheme)
//   commit      constraint.commit(k, t, q^(j), v^(j)) -> corrections dq, dv (n or empty), f, events;
//               the dynamics port receives that commit with the next predict (or flush()).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "stagger_core/model.hpp"
#include "stagger_core/pass_point.hpp"
#include "stagger_core/solver_config.hpp"

namespace stagger::core {

/// The constraint solver's answer to one pass.
struct PassForce {
  Eigen::VectorXd lambda;  // m, lambda^(j)
  Eigen::VectorXd f;       // n, B(qh)^T lambda^(j)
  double cond_s = 0.0;     // estimate of cond(S) at qh (0: not computed)
};

/// A step's commit in the constraint solver, which the dynamics module applies before its next
/// predictor: the committed state is (q + dq, v + dv); f (n or empty) re-evaluates a there.
struct Commit {
  Eigen::VectorXd dq, dv, f;         // n each, or empty: no correction
  std::vector<std::string> events;   // the events fired at the committed state
  int projection_iterations = 0;     // staggered-projected: Newton projections of q
};

/// The displacement solver, as the stepper sees it. Call order per step: predict, then apply (and
/// evaluate, Newton only) any number of times; commit() only between steps.
class DynamicsPort {
 public:
  virtual ~DynamicsPort() = default;
  /// Commits the previous step first when `previous` is not null, then begins step k at t with
  /// predictor 0..3. The returned point stays valid until the next call on this port.
  virtual const PassPoint& predict(std::int64_t k, double t, double h, int predictor, const Commit* previous) = 0;
  /// Moves the pass point of the step in progress to (q, v) (n each): Newton's trial points.
  virtual const PassPoint& evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) = 0;
  /// One pass with the constraint force f (n): the new iterate, as the next point.
  virtual const PassPoint& apply(const Eigen::VectorXd& f) = 0;
  /// Commits the last step when no predict follows (the end of the run, a checkpoint).
  virtual void commit(const Commit& commit) = 0;
};

/// The lambda-equation solver, as the stepper sees it. Per step: pass() one or more times, then
/// commit() once.
class ConstraintPort {
 public:
  virtual ~ConstraintPort() = default;
  /// lambda and f at the point (valid until the next call on this port); h: the step's size.
  virtual const PassForce& pass(std::int64_t k, double t, double h, const PassPoint& at) = 0;
  /// Commits step k at the final iterate (q, v) (n each) into `out`.
  virtual void commit(std::int64_t k, double t, double h, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
                      Commit& out) = 0;
  /// Undoes the commit of step k, the last one: the state before it, exactly (a rejected step).
  virtual void rollback(std::int64_t k) = 0;
};

struct StepperSettings {
  int predictor = kDefaultPredictor;    // 0..3 (METHOD.md section 1)
  double tol = kDefaultTol;             // on max |Phi^(j) - Phi^(j-1)|
  int max_passes = kDefaultMaxPasses;   // 1: one pass, no iteration
  bool newton = false;                  // Newton on the pass point instead of the fixed point

  static StepperSettings of(const SolverConfig& config, bool newton) {
    return StepperSettings{config.predictor, config.tol, config.max_passes, newton};
  }
};

/// What a step produced, before the commit's corrections are applied.
struct StepResult {
  Eigen::VectorXd q, v;    // n, the final iterate (q^(j), v^(j))
  Eigen::VectorXd lambda;  // m, of the last pass
  Eigen::VectorXd phi;     // m, Phi(q^(j), v^(j), t)
  Eigen::VectorXd q_predicted;  // n, the predictor's q^(0) (the error estimate of --rtol)
  int passes = 0;          // passes (Newton: iterations)
  bool converged = false;
  double cond_s = 0.0;     // max over the step's passes (Newton's difference passes included)
  Commit commit;           // the constraint solver's commit of the step
};

/// Anything that turns step k into a StepResult: the Stepper below, or a module that runs it
/// remotely (the pass link).
class StepRunner {
 public:
  virtual ~StepRunner() = default;
  /// Runs step k to t, of size h, into `out` (its storage is reused from step to step).
  virtual void step(std::int64_t k, double t, double h, StepResult& out) = 0;
  /// The last step's commit, not yet applied by the dynamics module (null: none).
  virtual const Commit* pending() const = 0;
  /// Applies the pending commit in the dynamics module now (before a checkpoint, at the end).
  virtual void flush() = 0;
  /// Rejects step k, the last one run: the constraint solver undoes its commit, the pending commit
  /// is dropped (the dynamics module never applied it), and step k can be run again from the same
  /// state, bit for bit.
  virtual void rollback(std::int64_t k) = 0;
};

class Stepper final : public StepRunner {
 public:
  /// `model` evaluates Phi for the convergence test (its active rows may change between steps).
  Stepper(const scene_model::Model& model, DynamicsPort& dynamics, ConstraintPort& constraint, StepperSettings settings);

  void step(std::int64_t k, double t, double h, StepResult& out) override;
  const Commit* pending() const override { return has_pending_ ? &pending_ : nullptr; }
  void flush() override;
  void rollback(std::int64_t k) override;
  /// Forgets the pending commit: the dynamics module has applied it some other way.
  void drop_pending() { has_pending_ = false; }
  const StepperSettings& settings() const { return settings_; }

 private:
  void fixed_point(std::int64_t k, double t, StepResult& out);
  void newton(std::int64_t k, double t, StepResult& out);
  double h_ = 0.0;  // the step in progress
  // One pass at `at`: constraint, then dynamics with its force; out.q, out.v, out.phi, out.lambda.
  // Returns the new point (the dynamics port's, valid until its next call).
  const PassPoint& pass(std::int64_t k, double t, const PassPoint& at, StepResult& out);

  const scene_model::Model& model_;
  DynamicsPort& dynamics_;
  ConstraintPort& constraint_;
  StepperSettings settings_;
  Commit pending_;
  bool has_pending_ = false;
  Eigen::VectorXd phi_prev_;
};

}  // namespace stagger::core
