// Unit tests of the displacement solver (core/src/integrator.cpp): the trapezoidal
// rule M a = Q - f with delta = h/2 (METHOD.md section 1, integrator.hpp). References: closed-form
// motions (constant acceleration; the harmonic oscillator) and the predictor, history and
// correction formulas of METHOD.md section 1 written out here.
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/integrator.hpp"
#include "stagger_core/model.hpp"

namespace stagger::dynamics {
namespace {

using Eigen::VectorXd;

scene_model::Model model_from_text(const std::string& text) {
  return scene_model::Model(scene_model::parse_scene(text, "inline.pbtxt").description());
}

// A free particle, m = 2 kg, under gravity g = (0.3, -9.81) m/s^2; no constraints.
const char* const kFreeParticle = R"pb(
bodies { name: "p" particle { mass: 2.0 } initial_position: [0.5, 1.0] initial_velocity: [1.0, 2.0] }
forces { name: "gravity" gravity { g { x: 0.3 y: -9.81 } } }
)pb";

// A planar body (x, y, angle) on a spring-damper from a body point to the ground, with gravity:
// Q depends on q and v, so every predictor point gives a different M^-1 Q.
const char* const kSprungBody = R"pb(
bodies { name: "b" planar { mass: 2.0 inertia: 0.1 } points { name: "tip" local { x: 0.3 y: 0.1 } } }
forces { name: "s" spring { a { body: "b" point: "tip" } b { at { x: -0.4 y: 0.6 } } stiffness: 40 damping: 1.5 rest_length: 0.3 } }
forces { name: "gravity" gravity { g { y: -9.81 } } }
)pb";

VectorXd vec3(double a, double b, double c) {
  VectorXd out(3);
  out << a, b, c;
  return out;
}

double max_abs(const VectorXd& x) { return x.cwiseAbs().maxCoeff(); }

TEST(Integrator, TrapezoidIsExactForConstantAcceleration) {
  // Reference: q = q0 + v0 t + g t^2 / 2, v = v0 + g t: the trapezoid integrates a constant a
  // exactly (q^{n+1} = q^n + h v^n + h^2/2 a). 10 steps of h = 0.1 to t = 1: rounding only, 1e-12.
  const scene_model::Model model = model_from_text(kFreeParticle);
  ASSERT_EQ(model.m(), 0);
  const double h = 0.1;
  const Eigen::Vector2d g(0.3, -9.81), q0(0.5, 1.0), v0(1.0, 2.0);
  Integrator integ(model, h, 0.0);
  integ.init(q0, v0, g);
  for (std::int64_t k = 1; k <= 10; ++k) {
    (void)integ.predict(k, 1);
    (void)integ.apply(VectorXd::Zero(2));
    integ.commit(VectorXd(), VectorXd(), VectorXd());
  }
  const double t = 1.0;
  const Eigen::Vector2d q_ref = q0 + v0 * t + 0.5 * g * t * t, v_ref = v0 + g * t;
  EXPECT_EQ(integ.committed_step(), 10);
  EXPECT_LE((integ.q() - q_ref).cwiseAbs().maxCoeff(), 1e-12) << "q = " << integ.q().transpose() << " ref " << q_ref.transpose();
  EXPECT_LE((integ.v() - v_ref).cwiseAbs().maxCoeff(), 1e-12) << "v = " << integ.v().transpose() << " ref " << v_ref.transpose();
  EXPECT_LE((integ.a() - g).cwiseAbs().maxCoeff(), 1e-12) << "a = " << integ.a().transpose();
}

TEST(Integrator, IteratedTrapezoidIsSecondOrder) {
  // Reference: a particle (m = 1) on a zero-rest-length spring k = 4 to the origin is a harmonic
  // oscillator, omega = 2: x(t) = x0 cos(2t) + vx0/2 sin(2t). Passes are iterated to convergence
  // (contraction delta^2 omega^2 <= 4e-4 per pass, 20 passes). The trapezoid's global error is
  // O(h^2): halving h must shrink the error at t = 1 by 2^2 (STYLE.md), within 0.1 in log2.
  const scene_model::Model model = model_from_text(R"pb(
bodies { name: "p" particle { mass: 1.0 } }
forces { name: "s" spring { a { body: "p" } b { at { x: 0 y: 0 } } stiffness: 4 } }
)pb");
  const Eigen::Vector2d q0(1.0, 0.5), v0(0.0, 1.0);
  auto error_at_1s = [&](double h) {
    Integrator integ(model, h, 0.0);
    integ.init(q0, v0, -4.0 * q0);
    const auto steps = static_cast<std::int64_t>(std::llround(1.0 / h));
    for (std::int64_t k = 1; k <= steps; ++k) {
      (void)integ.predict(k, 1);
      for (int pass = 0; pass < 20; ++pass) (void)integ.apply(VectorXd::Zero(2));
      integ.commit(VectorXd(), VectorXd(), VectorXd());
    }
    const Eigen::Vector2d ref = q0 * std::cos(2.0) + v0 / 2.0 * std::sin(2.0);
    return (integ.q() - ref).norm();
  };
  const double e_2h = error_at_1s(0.02), e_h = error_at_1s(0.01);
  EXPECT_NEAR(std::log2(e_2h / e_h), 2.0, 0.1) << "e(2h) = " << e_2h << " e(h) = " << e_h;
}

TEST(Integrator, PredictorsGiveTheirPoints) {
  // Reference: METHOD.md section 1 step 0: pred 0 (q, v); pred 1 (q + h v + h^2/2 a, v + h a);
  // pred 2 (q + h v, v + h a); pred 3 (q + h v, v). With them hq = q + delta v, a_free =
  // M^-1 Q(qh, vh), w = v + delta a + delta a_free. Same arithmetic: rounding-level, 1e-14.
  const scene_model::Model model = model_from_text(kSprungBody);
  const double h = 0.05, delta = h / 2;
  const VectorXd q = vec3(0.2, -0.1, 0.7), v = vec3(1.5, -0.8, 3.0), a = vec3(-2.0, 4.0, 12.0);
  const VectorXd points_q[4] = {q, q + h * v + (h * h / 2) * a, q + h * v, q + h * v};
  const VectorXd points_v[4] = {v, v + h * a, v + h * a, v};
  for (int p = 0; p < 4; ++p) {
    Integrator integ(model, h, 0.0);
    integ.init(q, v, a);
    const PassPoint pt = integ.predict(1, p);
    const VectorXd a_free = model.inv_mass().cwiseProduct(model.Q(points_q[p], points_v[p], h));
    EXPECT_LE(max_abs(pt.q - points_q[p]), 1e-14) << "pred " << p << " qh " << pt.q.transpose();
    EXPECT_LE(max_abs(pt.v - points_v[p]), 1e-14) << "pred " << p << " vh " << pt.v.transpose();
    EXPECT_LE(max_abs(pt.hq - (q + delta * v)), 1e-14) << "pred " << p << " hq " << pt.hq.transpose();
    EXPECT_LE(max_abs(pt.a_free - a_free), 1e-14 * (1 + max_abs(a_free))) << "pred " << p << " a_free " << pt.a_free.transpose();
    const VectorXd w = v + delta * a + delta * a_free;
    EXPECT_LE(max_abs(pt.w - w), 1e-14 * (1 + max_abs(w))) << "pred " << p << " w " << pt.w.transpose();
  }
  // The four points are distinct here (v, a != 0), so the checks above tell them apart.
  EXPECT_GE(max_abs(points_q[1] - points_q[2]), 1e-3);
  EXPECT_GE(max_abs(points_v[2] - points_v[3]), 1e-2);
}

TEST(Integrator, ApplyAndCommitFollowTheTrapezoid) {
  // Reference: a = a_free - M^-1 f, v = hv + delta a, q = hq + delta v (integrator.hpp); the
  // returned point is the next pass point at (q, v); commit without corrections keeps them.
  const scene_model::Model model = model_from_text(kSprungBody);
  const double h = 0.05, delta = h / 2;
  const VectorXd q = vec3(0.2, -0.1, 0.7), v = vec3(1.5, -0.8, 3.0), a = vec3(-2.0, 4.0, 12.0);
  const VectorXd f = vec3(0.4, -1.2, 0.05);
  Integrator integ(model, h, 0.0);
  integ.init(q, v, a);
  const PassPoint pt = integ.predict(1, 1);
  const PassPoint next = integ.apply(f);
  const VectorXd ak = pt.a_free - model.inv_mass().cwiseProduct(f);
  const VectorXd vk = v + delta * a + delta * ak;
  const VectorXd qk = q + delta * v + delta * vk;
  EXPECT_LE(max_abs(next.q - qk), 1e-14) << next.q.transpose() << " vs " << qk.transpose();
  EXPECT_LE(max_abs(next.v - vk), 1e-14) << next.v.transpose() << " vs " << vk.transpose();
  const VectorXd a_free_k = model.inv_mass().cwiseProduct(model.Q(qk, vk, h));
  EXPECT_LE(max_abs(next.a_free - a_free_k), 1e-14 * (1 + max_abs(a_free_k)));
  integ.commit(VectorXd(), VectorXd(), VectorXd());
  EXPECT_LE(max_abs(integ.q() - qk), 1e-14);
  EXPECT_LE(max_abs(integ.v() - vk), 1e-14);
  EXPECT_LE(max_abs(integ.a() - ak), 1e-14 * (1 + max_abs(ak)));
  EXPECT_EQ(integ.committed_step(), 1);
}

TEST(Integrator, CommitAppliesCorrectionsAndReevaluatesAcceleration) {
  // Reference: METHOD.md section 5 step 6: q += dq, v += dv, then a = M^-1 (Q(q, v) - f) at the
  // corrected state. The spring makes Q depend on q and v, so a differs from the pass's a.
  const scene_model::Model model = model_from_text(kSprungBody);
  const double h = 0.05;
  const VectorXd q = vec3(0.2, -0.1, 0.7), v = vec3(1.5, -0.8, 3.0), a = vec3(-2.0, 4.0, 12.0);
  const VectorXd f = vec3(0.4, -1.2, 0.05), f_commit = vec3(-0.3, 0.9, 0.2);
  const VectorXd dq = vec3(1e-3, -2e-3, 5e-3), dv = vec3(-0.05, 0.02, 0.1);
  Integrator integ(model, h, 0.0);
  integ.init(q, v, a);
  const PassPoint pt = integ.predict(1, 1);
  const PassPoint next = integ.apply(f);
  const VectorXd ak = pt.a_free - model.inv_mass().cwiseProduct(f);  // the pass's a, kept without f
  integ.commit(dq, dv, f_commit);
  const VectorXd q_ref = next.q + dq, v_ref = next.v + dv;
  const VectorXd a_ref = model.inv_mass().cwiseProduct(model.Q(q_ref, v_ref, h) - f_commit);
  EXPECT_LE(max_abs(integ.q() - q_ref), 1e-14) << integ.q().transpose() << " vs " << q_ref.transpose();
  EXPECT_LE(max_abs(integ.v() - v_ref), 1e-14) << integ.v().transpose() << " vs " << v_ref.transpose();
  EXPECT_LE(max_abs(integ.a() - a_ref), 1e-13 * (1 + max_abs(a_ref))) << integ.a().transpose() << " vs " << a_ref.transpose();
  EXPECT_GE(max_abs(integ.a() - ak), 1e-2) << "the correction did not change a: the test would not see a missing re-evaluation";
  // Wrong-size corrections are caller errors.
  (void)integ.predict(2, 1);
  (void)integ.apply(f);
  EXPECT_THROW(integ.commit(VectorXd::Zero(2), VectorXd(), VectorXd()), std::invalid_argument);
}

TEST(Integrator, CallOrderAndSizeErrors) {
  // Reference: integrator.hpp: predictor 0..3; a step must be predicted before it is applied;
  // sizes are checked with "expected N" (STYLE.md).
  const scene_model::Model model = model_from_text(kSprungBody);
  Integrator integ(model, 0.01, 0.0);
  integ.init(vec3(0.2, -0.1, 0.7), VectorXd::Zero(3), VectorXd::Zero(3));
  EXPECT_THROW((void)integ.apply(VectorXd::Zero(3)), Error) << "Apply before Predict";
  EXPECT_THROW(integ.commit(VectorXd(), VectorXd(), VectorXd()), Error) << "Commit before any pass";
  EXPECT_THROW((void)integ.predict(1, 4), Error);
  EXPECT_THROW((void)integ.predict(1, -1), Error);
  EXPECT_THROW((void)integ.predict(2, 1), Error) << "step 2 after committed step 0";
  (void)integ.predict(1, 1);
  try {
    (void)integ.apply(VectorXd::Zero(2));
    ADD_FAILURE() << "apply accepted f of 2 entries for n = 3";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("expected 3"), std::string::npos) << e.what();
  }
  (void)integ.apply(VectorXd::Zero(3));
  integ.commit(VectorXd(), VectorXd(), VectorXd());
  EXPECT_THROW((void)integ.apply(VectorXd::Zero(3)), Error) << "Apply after the commit, before the next Predict";
  EXPECT_THROW(Integrator(model, 0.0, 0.0), std::invalid_argument);
  EXPECT_THROW(integ.init(VectorXd::Zero(2), VectorXd::Zero(3), VectorXd::Zero(3)), std::invalid_argument);
}

TEST(Integrator, PredictorFourNamesTheRange) {
  // Reference: integrator.hpp: predictor 0..3; the error must say which range is valid.
  const scene_model::Model model = model_from_text(kFreeParticle);
  Integrator integ(model, 0.01, 0.0);
  integ.init(model.initial_q(), model.initial_v(), VectorXd::Zero(2));
  try {
    (void)integ.predict(1, 4);
    ADD_FAILURE() << "predictor 4 accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("0..3"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace stagger::dynamics
