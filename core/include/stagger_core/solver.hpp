// The lambda-equation solvers (METHOD.md section 1). A solver turns the dynamics module's pass
// point into lambda^{n+1} and the generalized constraint force f = B(qh)^T lambda (n).
// Call order per step: pass() one or more times, then commit() once.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "stagger_core/model.hpp"
#include "stagger_core/solver_config.hpp"

namespace stagger::constraint {

struct Settings {
  std::string method = "staggered";    // see methods()
  double eps = core::kDefaultEps;      // penalty parameter (units of Phi per unit of lambda)
  double h = 0.01;                     // step (s)
  double t0 = 0.0;                     // start time (s)
  double gamma = core::kDefaultGamma;  // Baumgarte gain, Eq. (14)/(19) and the nonholonomic Eq. (12) (1/s)
  double alpha = core::kDefaultAlpha;  // second-order Baumgarte: Phi_dd + 2 alpha Phi_d + beta^2 Phi = 0 (1/s)
  double beta = core::kDefaultBeta;    // (1/s)

  /// The solver's part of a run's configuration, at step h from t0.
  static Settings of(const core::SolverConfig& config, double h, double t0) {
    return Settings{config.method, config.eps, h, t0, config.gamma, config.alpha, config.beta};
  }
};

/// Pass input, all at time level n+1 (iterate k): see dynamics::PassPoint.
struct PassInput {
  std::int64_t step = 0;
  double t = 0.0;
  Eigen::VectorXd q, v, w, hq, a_free;  // n each
};

struct PassOutput {
  Eigen::VectorXd lambda;  // m
  Eigen::VectorXd f;       // n, B(qh)^T lambda
  double cond_s = 0.0;     // estimate of cond(S) at qh (0: not computed, m > 64)
};

struct CommitOutput {
  Eigen::VectorXd dq, dv, f;  // n each, or empty when the method corrects nothing
  int projection_iterations = 0;
};

/// The parts of the pass point a method reads besides q and v (which every method and the stepper's
/// convergence test read): over the pass link the others are not sent (Apply.omit, Predict.omit).
struct PointNeeds {
  bool w = true, hq = true, a_free = true;
};

class Solver {
 public:
  virtual ~Solver() = default;
  /// What pass() reads of its input now (the active rows may change it); all of it unless said.
  virtual PointNeeds needs() const { return {}; }
  /// Committed state at step 0: q, v (n), lambda (m).
  virtual void init(const Eigen::VectorXd& q, const Eigen::VectorXd& v, const Eigen::VectorXd& lambda) = 0;
  virtual PassOutput pass(const PassInput& in) = 0;
  /// Commits step `step` at the final iterate q, v (n).
  virtual CommitOutput commit(std::int64_t step, double t, const Eigen::VectorXd& q, const Eigen::VectorXd& v) = 0;
  /// After an event changed the model's rows (between steps): row i of the new set was row
  /// old_of_new[i] before, or is new (-1) and starts with lambda = lambda_d = 0 (METHOD.md
  /// section 1). q, v (n) are the committed state at t.
  virtual void remap(const std::vector<int>& old_of_new, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
                     double t) = 0;
  /// A restart after an impact (SolverConfig::restart_at_events): the committed state is (q, v) at t with
  /// the consistent multipliers lambda (m); the multipliers' history starts again (lambda_d = 0). A method
  /// without such history ignores it.
  virtual void restart(const Eigen::VectorXd& lambda, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) {
    (void)lambda, (void)q, (void)v, (void)t;
  }
  /// The committed state between steps (for checkpoints), and its restoration: exact doubles.
  virtual std::vector<double> save() const = 0;
  virtual void restore(const std::vector<double>& state) = 0;
  /// The size of the steps from now on (> 0): the iteration matrix eps I + delta^2 S (delta = h/2) and
  /// the trapezoid's histories follow it; the state (lambda, its derivative, Phi^n, the Baumgarte
  /// integral) is carried as it is. A solver without h in its equations ignores it.
  virtual void set_step(double h) { (void)h; }
};

/// Concatenates vectors, and splits them back (each prefixed by its size).
void pack(std::vector<double>& out, const Eigen::VectorXd& x);
Eigen::VectorXd unpack(const std::vector<double>& in, std::size_t& at);

/// Entry i of the result is old[old_of_new[i]], or 0 for a new row.
Eigen::VectorXd remap_rows(const Eigen::VectorXd& old, const std::vector<int>& old_of_new);

/// The methods built in.
const std::vector<std::string>& methods();

/// Throws std::invalid_argument for an unknown method or eps < 0.
std::unique_ptr<Solver> make_solver(const scene_model::Model& model, const Settings& settings);

}  // namespace stagger::constraint
