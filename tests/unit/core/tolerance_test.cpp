// core::choose_for_tolerance (docs/method.md 5.11) and scene_model::impact_velocity_change (5.12).
#include "stagger_core/tolerance.hpp"

#include <cmath>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/model.hpp"
#include "test_support.hpp"

namespace stagger::core {
namespace {

scene_model::Model model_of(const char* scene) {
  return scene_model::Model(scene_model::load_scene_file(test::source_path(scene)).description());
}

TEST(Tolerance, EpsTolAndPassesFollowTheTolerance) {
  const scene_model::Model m = model_of("scenes/slider_crank.pbtxt");
  const ToleranceChoice c = choose_for_tolerance(m, m.initial_q(), 0.0, 1e-6, 1e-6, 0.01);
  const Eigen::MatrixXd S = scene_model::schur(m, m.B(m.initial_q(), 0.0));
  const double sigma_max = S.selfadjointView<Eigen::Lower>().eigenvalues().maxCoeff();
  EXPECT_NEAR(c.eps, 1e-6 * 0.005 * 0.005 * sigma_max, 1e-9 * c.eps);  // measured 1.48e-10
  EXPECT_NEAR(c.tol, 1e-9, 1e-24);
  EXPECT_EQ(c.max_passes, 30);
  EXPECT_GT(c.cond_s0, 1.0);
  EXPECT_LT(c.cond_s0, kRegularConditionMax);
  EXPECT_EQ(c.eps_reason.rfind("S is regular at t0", 0), 0u) << c.eps_reason;
  // The floor of the pass tolerance, and atol below rtol.
  EXPECT_EQ(choose_for_tolerance(m, m.initial_q(), 0.0, 1e-12, 1e-12, 0.01).tol, 1e-13);
  EXPECT_NEAR(choose_for_tolerance(m, m.initial_q(), 0.0, 1e-6, 1e-8, 0.01).tol, 1e-11, 1e-26);
}

TEST(Tolerance, SingularSGivesARegularizationScaledToTheTolerance) {
  // Dependent rows: S is singular at the start; eps follows rtol (h0/2)^2 sigma_max(S) all the same.
  const scene_model::Model m = model_of("scenes/pendulum_redundant.pbtxt");
  const ToleranceChoice c = choose_for_tolerance(m, m.initial_q(), 0.0, 1e-6, 1e-6, 0.01);
  EXPECT_TRUE(std::isinf(c.cond_s0) || c.cond_s0 > kRegularConditionMax) << c.cond_s0;
  const double delta0 = 0.005;
  const Eigen::MatrixXd S = scene_model::schur(m, m.B(m.initial_q(), 0.0));
  const double sigma_max = S.selfadjointView<Eigen::Lower>().eigenvalues().maxCoeff();
  EXPECT_NEAR(c.eps, 1e-6 * delta0 * delta0 * sigma_max, 1e-6 * c.eps);
  EXPECT_GT(c.eps, 0.0);
  EXPECT_EQ(c.eps_reason.rfind("S is singular at t0", 0), 0u) << c.eps_reason;
}

TEST(Tolerance, RowsAnEventMayAddCount) {
  const scene_model::Model m = model_of("scenes/three_link_deploy_a.pbtxt");
  const ToleranceChoice c = choose_for_tolerance(m, m.initial_q(), 0.0, 1e-6, 1e-6, 0.01);
  EXPECT_EQ(c.eps_reason.rfind("S (with every row an event may add) is regular", 0), 0u) << c.eps_reason;
}

// The plastic impact on the pendulum: the radial part of v is taken out, the tangential part stays.
TEST(Tolerance, ImpactRemovesTheVelocityAlongTheRowsOnly) {
  const scene_model::Model m = model_of("scenes/pendulum.pbtxt");
  const Eigen::Vector2d q(0.6, -0.8);
  const Eigen::Vector2d radial = 0.3 * q, tangential = 2.0 * Eigen::Vector2d(0.8, 0.6);
  const Eigen::VectorXd v = radial + tangential;
  const Eigen::VectorXd dv = scene_model::impact_velocity_change(m, q, v, 0.0);
  EXPECT_NEAR((dv + radial).norm(), 0.0, 1e-15);
  EXPECT_NEAR((m.B(q, 0.0) * (v + dv)).norm(), 0.0, 1e-15);
}

}  // namespace
}  // namespace stagger::core
