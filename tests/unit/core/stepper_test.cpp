// core::Stepper against fake ports: the call order of a step, convergence, non-convergence, one
// pass, the commit carried by the next predict, and Newton on a map whose fixed point is known.
#include "stagger_core/stepper.hpp"

#include <algorithm>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "stagger_core/model.hpp"
#include "scene_io/scene.hpp"
#include "test_support.hpp"

namespace stagger::core {
namespace {

// The pendulum: n = 2 (x, y), m = 1, Phi = x^2 + y^2 - 1.
scene_model::Model pendulum() {
  return scene_model::Model(scene_model::load_scene_file(test::source_path("scenes/pendulum.pbtxt")).description());
}

// The dynamics as a map on the pass point x = (q, v): apply() returns G(x) = A x + b (f ignored),
// so the fixed point iteration converges linearly (|A| < 1) to x* = (I - A)^-1 b.
class FakeDynamics final : public DynamicsPort {
 public:
  FakeDynamics(Eigen::MatrixXd A, Eigen::VectorXd b, std::vector<std::string>& log) : A_(std::move(A)), b_(std::move(b)), log_(log) {}
  const PassPoint& predict(std::int64_t k, double, double, int predictor, const Commit* previous) override {
    log_.push_back("predict " + std::to_string(k) + " p" + std::to_string(predictor) + (previous ? " +commit" : ""));
    if (previous) last_commit_dq = previous->dq;
    Eigen::VectorXd x0(4);
    x0 << 1.0, 1.0, 0.0, 0.0;  // Phi = 1; x0 - x* is not tangent to Phi = 0 at x*
    return set(x0);
  }
  const PassPoint& evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) override {
    log_.push_back("evaluate");
    Eigen::VectorXd x(4);
    x << q, v;
    return set(x);
  }
  const PassPoint& apply(const Eigen::VectorXd& f) override {
    log_.push_back("apply");
    EXPECT_EQ(f.size(), 2);
    return set(A_ * x_ + b_);
  }
  void commit(const Commit& c) override {
    log_.push_back("commit dynamics");
    last_commit_dq = c.dq;
  }
  Eigen::VectorXd last_commit_dq;

 private:
  const PassPoint& set(const Eigen::VectorXd& x) {
    x_ = x;
    point_.q = x.head(2);
    point_.v = x.tail(2);
    point_.w = point_.hq = point_.a_free = Eigen::VectorXd::Zero(2);
    return point_;
  }
  Eigen::MatrixXd A_;
  Eigen::VectorXd b_, x_;
  PassPoint point_;
  std::vector<std::string>& log_;
};

class FakeConstraint final : public ConstraintPort {
 public:
  explicit FakeConstraint(std::vector<std::string>& log) : log_(log) {}
  const PassForce& pass(std::int64_t, double, double, const PassPoint& at) override {
    log_.push_back("pass");
    force_.lambda = Eigen::VectorXd::Constant(1, at.q[0]);
    force_.f = at.q;
    force_.cond_s = static_cast<double>(log_.size());
    return force_;
  }
  void rollback(std::int64_t k) override { log_.push_back("rollback constraint " + std::to_string(k)); }
  void commit(std::int64_t k, double, double, const Eigen::VectorXd&, const Eigen::VectorXd&, Commit& out) override {
    log_.push_back("commit constraint " + std::to_string(k));
    out.dq = Eigen::VectorXd::Constant(2, static_cast<double>(k));
    out.events = {"e" + std::to_string(k)};
  }

 private:
  std::vector<std::string>& log_;
  PassForce force_;
};

// G contracts by `rate` towards x* = (0.6, 0.8, 0, 0), a point on the unit circle.
struct Contraction {
  Eigen::MatrixXd A;
  Eigen::VectorXd b;
  explicit Contraction(double rate) : A(rate * Eigen::MatrixXd::Identity(4, 4)), b(4) {
    Eigen::VectorXd x_star(4);
    x_star << 0.6, 0.8, 0.0, 0.0;
    b = (Eigen::MatrixXd::Identity(4, 4) - A) * x_star;
  }
};

TEST(Stepper, CallOrderAndCommitCarriedByTheNextPredict) {
  const scene_model::Model model = pendulum();
  std::vector<std::string> log;
  const Contraction g(0.0);  // G(x) = x*: the second pass changes nothing
  FakeDynamics dynamics(g.A, g.b, log);
  FakeConstraint constraint(log);
  Stepper stepper(model, dynamics, constraint, StepperSettings{2, 1e-12, 30, false});
  StepResult out;
  stepper.step(1, 0.01, 0.01, out);
  EXPECT_EQ(log, (std::vector<std::string>{"predict 1 p2", "pass", "apply", "pass", "apply", "commit constraint 1"}));
  EXPECT_EQ(out.passes, 2);
  EXPECT_TRUE(out.converged);
  ASSERT_NE(stepper.pending(), nullptr);
  EXPECT_EQ(out.commit.events, std::vector<std::string>{"e1"});
  EXPECT_NEAR(out.phi[0], 0.0, 1e-15);  // 0.36 + 0.64 - 1
  EXPECT_DOUBLE_EQ(out.lambda[0], 0.6);
  EXPECT_DOUBLE_EQ(out.cond_s, 4.0);  // the max over the passes (log sizes 1 and 3)
  log.clear();
  stepper.step(2, 0.02, 0.01, out);
  EXPECT_EQ(log.front(), "predict 2 p2 +commit");
  EXPECT_EQ(dynamics.last_commit_dq, Eigen::VectorXd::Constant(2, 1.0));
  log.clear();
  stepper.flush();
  stepper.flush();  // nothing pending any more
  EXPECT_EQ(log, std::vector<std::string>{"commit dynamics"});
  EXPECT_EQ(dynamics.last_commit_dq, Eigen::VectorXd::Constant(2, 2.0));
  EXPECT_EQ(stepper.pending(), nullptr);
}

// A rejected step: the constraint solver undoes its commit, the pending commit is dropped, and the
// step runs again from the same state (its predict carries no commit), with the same result.
TEST(Stepper, RollbackUndoesTheCommitAndRunsTheStepAgain) {
  const scene_model::Model model = pendulum();
  std::vector<std::string> log;
  const Contraction g(0.0);
  FakeDynamics dynamics(g.A, g.b, log);
  FakeConstraint constraint(log);
  Stepper stepper(model, dynamics, constraint, StepperSettings{2, 1e-12, 30, false});
  StepResult first, again;
  stepper.step(1, 0.01, 0.01, first);
  stepper.step(2, 0.02, 0.01, first);
  log.clear();
  stepper.rollback(2);
  EXPECT_EQ(stepper.pending(), nullptr);
  stepper.step(2, 0.02, 0.01, again);
  EXPECT_EQ(log, (std::vector<std::string>{"rollback constraint 2", "predict 2 p2", "pass", "apply", "pass", "apply",
                                           "commit constraint 2"}));
  EXPECT_EQ(again.q, first.q);
  EXPECT_EQ(again.lambda, first.lambda);
  log.clear();
  stepper.step(3, 0.03, 0.01, again);
  EXPECT_EQ(log.front(), "predict 3 p2 +commit");  // the retried step's commit goes on as usual
}

TEST(Stepper, FixedPointConvergesAtTheToleranceOnPhi) {
  const scene_model::Model model = pendulum();
  std::vector<std::string> log;
  const Contraction g(0.5);
  FakeDynamics dynamics(g.A, g.b, log);
  FakeConstraint constraint(log);
  // |x^(j) - x*| = 0.5^j |x^(0) - x*|: Phi's change falls below 1e-6 after about 20 passes.
  Stepper stepper(model, dynamics, constraint, StepperSettings{1, 1e-6, 100, false});
  StepResult out;
  stepper.step(1, 0.01, 0.01, out);
  EXPECT_TRUE(out.converged);
  EXPECT_GE(out.passes, 15);
  EXPECT_LE(out.passes, 25);
  EXPECT_NEAR(out.q[0], 0.6, 1e-5);
  EXPECT_NEAR(out.q[1], 0.8, 1e-5);
}

TEST(Stepper, NonConvergenceAfterMaxPassesIsReported) {
  const scene_model::Model model = pendulum();
  std::vector<std::string> log;
  const Contraction g(0.9);
  FakeDynamics dynamics(g.A, g.b, log);
  FakeConstraint constraint(log);
  Stepper stepper(model, dynamics, constraint, StepperSettings{1, 1e-12, 4, false});
  StepResult out;
  stepper.step(1, 0.01, 0.01, out);
  EXPECT_EQ(out.passes, 4);
  EXPECT_FALSE(out.converged);
  EXPECT_EQ(std::count(log.begin(), log.end(), "apply"), 4);
}

TEST(Stepper, OnePassSchemeIsConvergedByDefinition) {
  const scene_model::Model model = pendulum();
  std::vector<std::string> log;
  const Contraction g(0.9);
  FakeDynamics dynamics(g.A, g.b, log);
  FakeConstraint constraint(log);
  Stepper stepper(model, dynamics, constraint, StepperSettings{1, 1e-12, 1, false});
  StepResult out;
  stepper.step(1, 0.01, 0.01, out);
  EXPECT_EQ(out.passes, 1);
  EXPECT_TRUE(out.converged);
}

// Newton on G(x) - x = 0 with a linear G: one Newton step from the first pass lands on x* (the
// forward differences of a linear map are exact to rounding), the next pass confirms it.
TEST(Stepper, NewtonSolvesALinearMapInOneIteration) {
  const scene_model::Model model = pendulum();
  std::vector<std::string> log;
  const Contraction g(0.99);  // the fixed point would need about 2,000 passes
  FakeDynamics dynamics(g.A, g.b, log);
  FakeConstraint constraint(log);
  Stepper stepper(model, dynamics, constraint, StepperSettings{1, 1e-9, 30, true});
  StepResult out;
  stepper.step(1, 0.01, 0.01, out);
  EXPECT_TRUE(out.converged);
  EXPECT_EQ(out.passes, 2);
  EXPECT_NEAR(out.q[0], 0.6, 1e-7);
  EXPECT_NEAR(out.q[1], 0.8, 1e-7);
  // 2n = 4 trial points for the Jacobian, then the Newton point.
  EXPECT_EQ(std::count(log.begin(), log.end(), "evaluate"), 5);
  EXPECT_EQ(std::count(log.begin(), log.end(), "pass"), 1 + 4 + 1);
  EXPECT_EQ(log.back(), "commit constraint 1");
}

}  // namespace
}  // namespace stagger::core
