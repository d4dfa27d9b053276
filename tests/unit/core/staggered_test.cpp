// Unit tests of the staggered lambda equation (core/src/staggered.cpp, solver.cpp).
// One step is driven by hand (dynamics::Integrator predict with predictor 1, Solver::pass,
// Integrator::apply) and the multiplier is checked against the equations of METHOD.md section 1,
// written out here independently: B, M, Q and Phi from the closed forms in the scene headers
// (scenes/slider_crank.pbtxt, scenes/knife_edge.pbtxt, scenes/pendulum.pbtxt), S and w formed here.
//
// Error model for the residual checks: the solver factors eps I + delta^2 S (m <= 3, cond <= 1e4
// here) by Cholesky, so the relative residual ||A lambda - rhs|| / (||A|| ||lambda|| + ||rhs||) is
// a few 1e-16; 1e-10 leaves room for the independent evaluation of B and w (same formulas, other
// rounding) amplified by cond(A).
#include <cmath>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/integrator.hpp"
#include "stagger_core/model.hpp"
#include "stagger_core/solver.hpp"
#include "test_support.hpp"

namespace stagger::constraint {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

scene_model::Model load_model(const std::string& file) {
  return scene_model::Model(scene_model::load_scene_file(test::source_path(file)).description());
}

double relative_residual(const MatrixXd& A, const VectorXd& x, const VectorXd& rhs) {
  return (A * x - rhs).norm() / (A.norm() * x.norm() + rhs.norm());
}

// The crank of scenes/slider_crank.pbtxt, q = (theta, phi, x, y): r = 0.1, l1 = 0.2, l - l1 = 0.2,
// M = diag(J1, J2, m, m) = diag(0.01, 0.4^2/12, 1, 1), Q = (0, 0, 0, -m g), g = 9.81.
namespace crank {
constexpr double kR = 0.1, kL1 = 0.2, kLL1 = 0.2, kG = 9.81;
VectorXd inv_mass() {
  VectorXd out(4);
  out << 1.0 / 0.01, 1.0 / 0.013333333333333334, 1.0, 1.0;
  return out;
}
VectorXd Q() {
  VectorXd out(4);
  out << 0.0, 0.0, 0.0, -kG;
  return out;
}
MatrixXd B(const VectorXd& q) {  // Eq. (34) with the corrected (phi, lambda_1) entry
  MatrixXd out(3, 4);
  out << -kR * std::sin(q[0]), -kL1 * std::sin(q[1]), -1, 0,  //
      kR * std::cos(q[0]), kL1 * std::cos(q[1]), 0, -1,       //
      0, kLL1 * std::cos(q[1]), 0, 1;
  return out;
}
VectorXd phi(const VectorXd& q) {  // Eq. (33)
  VectorXd out(3);
  out << kR * std::cos(q[0]) - q[2] + kL1 * std::cos(q[1]), kR * std::sin(q[0]) - q[3] + kL1 * std::sin(q[1]),
      kLL1 * std::sin(q[1]) + q[3];
  return out;
}
}  // namespace crank

// A consistent-ish crank state: the scene's initial state (consistent) perturbed by a fixed-seed
// random 1e-3 in q and 1e-2 in v, so Phi^0 != 0 and B v^0 != 0.
struct Start {
  VectorXd q, v, a, lambda;
};
Start crank_start(const scene_model::Model& model) {
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Start s{model.initial_q(), model.initial_v(), {}, {}};
  for (int i = 0; i < 4; ++i) s.q[i] += 1e-3 * u(rng);
  for (int i = 0; i < 4; ++i) s.v[i] += 1e-2 * u(rng);
  const scene_model::InitialState init = scene_model::consistent_initial_state(model, s.q, s.v, 0.0);
  s.a = init.a;
  s.lambda = init.lambda;
  return s;
}

PassInput to_input(const dynamics::PassPoint& p, std::int64_t step, double t) {
  PassInput in;
  in.step = step;
  in.t = t;
  in.q = p.q;
  in.v = p.v;
  in.w = p.w;
  in.hq = p.hq;
  in.a_free = p.a_free;
  return in;
}

// The pass point of predictor 1 (METHOD.md section 1), written out here.
struct Point {
  VectorXd qh, vh, hq, hv, w;
};
Point predictor1(const VectorXd& q, const VectorXd& v, const VectorXd& a, const VectorXd& a_free,
                 double h) {
  const double delta = h / 2;
  Point p;
  p.qh = q + h * v + (h * h / 2) * a;
  p.vh = v + h * a;
  p.hq = q + delta * v;
  p.hv = v + delta * a;
  p.w = p.hv + delta * a_free;
  return p;
}

// ---------------------------------------------------------------------------------------------

class CrankStep : public ::testing::TestWithParam<double> {};  // parameter: eps

TEST_P(CrankStep, LiteralLambdaSolvesEquation31) {
  // Reference: (eps I + delta^2 S) lambda = eps hl + delta B w with B = B(qh), S = B M^-1 B^T,
  // w = hv + delta M^-1 Q(qh), qh of predictor 1 (METHOD.md section 1); the crank is scleronomic
  // (no dPhi/dt term). Step 1: hl = lambda^0 (lambda_d^0 = 0). Later steps: hl = lambda^n +
  // delta lambda_d^n with lambda_d^n = (lambda^n - hl^{n-1})/delta, i.e. hl^n = 2 lambda^n - hl^{n-1};
  // three steps, so that a lambda_d formed from lambda^{n-1} instead of hl^{n-1} shows.
  const double eps = GetParam(), h = 0.01, delta = h / 2;
  const scene_model::Model model = load_model("scenes/slider_crank.pbtxt");
  const Start s = crank_start(model);
  dynamics::Integrator integ(model, h, 0.0);
  integ.init(s.q, s.v, s.a);
  const auto solver = make_solver(model, Settings{"staggered", eps, h, 0.0});
  solver->init(s.q, s.v, s.lambda);
  VectorXd hl = s.lambda;
  for (std::int64_t step = 1; step <= 3; ++step) {
    const double t = static_cast<double>(step) * h;
    const Point ref = predictor1(integ.q(), integ.v(), integ.a(), crank::inv_mass().cwiseProduct(crank::Q()), h);
    const dynamics::PassPoint point = integ.predict(step, 1);
    ASSERT_LE((point.q - ref.qh).norm(), 1e-15) << "integrator qh " << point.q.transpose() << " vs " << ref.qh.transpose();
    const PassOutput out = solver->pass(to_input(point, step, t));
    const MatrixXd B = crank::B(ref.qh);
    const MatrixXd S = B * crank::inv_mass().asDiagonal() * B.transpose();
    const MatrixXd A = eps * MatrixXd::Identity(3, 3) + delta * delta * S;
    const VectorXd rhs = eps * hl + delta * B * ref.w;
    ASSERT_EQ(out.lambda.size(), 3);
    EXPECT_LE(relative_residual(A, out.lambda, rhs), 1e-10) << "step " << step << " lambda = " << out.lambda.transpose();
    EXPECT_LE((out.f - B.transpose() * out.lambda).norm(), 1e-10 * (1 + out.f.norm())) << "f = " << out.f.transpose();
    (void)integ.apply(out.f);
    integ.commit(VectorXd(), VectorXd(), VectorXd());
    const CommitOutput c = solver->commit(step, t, integ.q(), integ.v());
    EXPECT_EQ(c.dq.size(), 0) << "the literal scheme corrects nothing";
    hl = 2 * out.lambda - hl;
  }
}

TEST_P(CrankStep, PositionConsistentLambdaSolvesItsEquation) {
  // Reference: (eps I + delta^2 S) lambda = eps lambda^n - Phi^n + Phi(qh) + B (hq + delta w - qh)
  // (METHOD.md section 1, position-consistent), Phi from Eq. (33); Phi^0 != 0 at the perturbed start.
  // Step 2 uses lambda^1 and Phi^1 = Phi(q^1).
  const double eps = GetParam(), h = 0.01, delta = h / 2;
  const scene_model::Model model = load_model("scenes/slider_crank.pbtxt");
  const Start s = crank_start(model);
  ASSERT_GE(crank::phi(s.q).norm(), 1e-5) << "the start must violate Phi for the -Phi^n term to matter";
  dynamics::Integrator integ(model, h, 0.0);
  integ.init(s.q, s.v, s.a);
  const auto solver = make_solver(model, Settings{"staggered-position", eps, h, 0.0});
  solver->init(s.q, s.v, s.lambda);

  const PassOutput out = solver->pass(to_input(integ.predict(1, 1), 1, h));
  const Point ref = predictor1(s.q, s.v, s.a, crank::inv_mass().cwiseProduct(crank::Q()), h);
  const MatrixXd B = crank::B(ref.qh);
  const MatrixXd A = eps * MatrixXd::Identity(3, 3) + delta * delta * (B * crank::inv_mass().asDiagonal() * B.transpose());
  const VectorXd rhs = eps * s.lambda - crank::phi(s.q) + crank::phi(ref.qh) + B * (ref.hq + delta * ref.w - ref.qh);
  EXPECT_LE(relative_residual(A, out.lambda, rhs), 1e-10) << "lambda = " << out.lambda.transpose();

  (void)integ.apply(out.f);
  integ.commit(VectorXd(), VectorXd(), VectorXd());
  (void)solver->commit(1, h, integ.q(), integ.v());
  const PassOutput out2 = solver->pass(to_input(integ.predict(2, 1), 2, 2 * h));
  const Point ref2 = predictor1(integ.q(), integ.v(), integ.a(), crank::inv_mass().cwiseProduct(crank::Q()), h);
  const MatrixXd B2 = crank::B(ref2.qh);
  const MatrixXd A2 = eps * MatrixXd::Identity(3, 3) + delta * delta * (B2 * crank::inv_mass().asDiagonal() * B2.transpose());
  const VectorXd rhs2 =
      eps * out.lambda - crank::phi(integ.q()) + crank::phi(ref2.qh) + B2 * (ref2.hq + delta * ref2.w - ref2.qh);
  EXPECT_LE(relative_residual(A2, out2.lambda, rhs2), 1e-10) << "lambda^2 = " << out2.lambda.transpose();
}

TEST_P(CrankStep, LiteralStepEqualsDenseKktSolve) {
  // Independent computation: the literal step is a = M^-1 (Q - B^T lambda), v = hv + delta a and
  // eps (lambda - hl)/delta = B v. Dividing the last by delta gives the symmetric (n + m) system
  //   [ M   B^T               ] [a     ]   [ Q                              ]
  //   [ B   -(eps/delta^2) I  ] [lambda] = [ -B hv / delta - (eps/delta^2) hl ]
  // solved here by full-pivoting LU (no Schur complement, no Cholesky). At eps = 0 the step
  // enforces B(qh) v^{n+1} = 0 exactly (velocity level).
  const double eps = GetParam(), h = 0.01, delta = h / 2;
  const scene_model::Model model = load_model("scenes/slider_crank.pbtxt");
  const Start s = crank_start(model);
  dynamics::Integrator integ(model, h, 0.0);
  integ.init(s.q, s.v, s.a);
  const auto solver = make_solver(model, Settings{"staggered", eps, h, 0.0});
  solver->init(s.q, s.v, s.lambda);
  const PassOutput out = solver->pass(to_input(integ.predict(1, 1), 1, h));
  const dynamics::PassPoint after = integ.apply(out.f);

  const Point ref = predictor1(s.q, s.v, s.a, crank::inv_mass().cwiseProduct(crank::Q()), h);
  const MatrixXd B = crank::B(ref.qh);
  MatrixXd K = MatrixXd::Zero(7, 7);
  K.topLeftCorner(4, 4) = crank::inv_mass().cwiseInverse().asDiagonal();
  K.topRightCorner(4, 3) = B.transpose();
  K.bottomLeftCorner(3, 4) = B;
  K.bottomRightCorner(3, 3) = -(eps / (delta * delta)) * MatrixXd::Identity(3, 3);
  VectorXd rhs(7);
  rhs << crank::Q(), -B * ref.hv / delta - (eps / (delta * delta)) * s.lambda;
  const VectorXd x = K.fullPivLu().solve(rhs);
  const VectorXd lambda_kkt = x.tail(3), a_kkt = x.head(4);
  // Relative error of a dense LU solve of a system with cond(K) ~ 1e4: ~1e-12; allowed 1e-9.
  EXPECT_LE((out.lambda - lambda_kkt).norm(), 1e-9 * lambda_kkt.norm())
      << "solver " << out.lambda.transpose() << "\nKKT    " << lambda_kkt.transpose();
  const VectorXd v_kkt = ref.hv + delta * a_kkt;
  EXPECT_LE((after.v - v_kkt).norm(), 1e-9 * v_kkt.norm()) << "v^{n+1} " << after.v.transpose() << " vs " << v_kkt.transpose();
  EXPECT_LE((after.q - (ref.hq + delta * v_kkt)).norm(), 1e-9 * after.q.norm()) << "q^{n+1} " << after.q.transpose();
  if (eps == 0.0) {
    // The velocity-level constraint at the pass point, |B(qh) v^{n+1}| (v ~ 0.4 m/s, B ~ 1).
    EXPECT_LE((B * after.v).norm(), 1e-10) << "B(qh) v^{n+1} = " << (B * after.v).transpose();
  } else {
    // eps > 0: eps lambda_d = B v, lambda_d = (lambda - hl)/delta.
    const VectorXd residual = B * after.v - eps * (out.lambda - s.lambda) / delta;
    EXPECT_LE(residual.norm(), 1e-10) << "B v - eps lambda_d = " << residual.transpose();
  }
}

std::string eps_name(const ::testing::TestParamInfo<double>& info) {
  static const char* const kNames[] = {"Zero", "OneEMinus6", "OneEMinus3"};
  return kNames[info.index];
}

INSTANTIATE_TEST_SUITE_P(Eps, CrankStep, ::testing::Values(0.0, 1e-6, 1e-3), eps_name);

// ---------------------------------------------------------------------------------------------
// A rheonomic row: a rotor driven along f(t) = 0.5 + 2 t + 0.3 sin(3 t), with a mass 0.5 kg at
// com (0.1, 0) under gravity. Closed forms: q = (th), M = 0.02, Q = -0.5 * 9.81 * 0.1 cos(th),
// Phi = th - f(t) (rad), B = 1, S = 50, dPhi/dt = -f'(t) = -(2 + 0.9 cos(3 t)).

const char* const kDrivenRotor = R"pb(
bodies { name: "r" rotor { inertia: 0.02 mass: 0.5 com { x: 0.1 y: 0 } } initial_position: [0.5] initial_velocity: [2.9] }
constraints { name: "drive" driven_angle { body_b: "r" poly: [0.5, 2.0] amplitude: 0.3 omega: 3.0 } }
forces { name: "gravity" gravity { g { y: -9.81 } } }
)pb";

namespace driven {
double f(double t) { return 0.5 + 2.0 * t + 0.3 * std::sin(3.0 * t); }
double phi_t(double t) { return -(2.0 + 0.9 * std::cos(3.0 * t)); }
double Q(double th) { return -0.5 * 9.81 * 0.1 * std::cos(th); }
constexpr double kInvMass = 1.0 / 0.02, kS = 1.0 / 0.02;
}  // namespace driven

TEST(DrivenRotorStep, BothVariantsCarryTheExplicitTimeDerivative) {
  // Reference, literal (eps lambda_d = B v + dPhi/dt at t^{n+1}, lambda_d = (lambda - hl)/delta,
  // v = w - delta M^-1 B^T lambda, times delta):
  //   (eps + delta^2 S) lambda = eps hl + delta (B w + dPhi/dt(t^{n+1}))
  // (staggered.cpp header; METHOD.md section 1 prints the last term as delta^2 dPhi/dt, which has
  // the wrong units: delta B w is in units of Phi, so is delta dPhi/dt). Position-consistent:
  //   (eps + delta^2 S) lambda = eps lambda^n - Phi(q^n, t^n) + Phi(qh, t^{n+1}) + B (hq + delta w - qh).
  // At eps = 0 the literal step enforces B v^{n+1} + dPhi/dt(t^{n+1}) = 0.
  const double h = 0.01, delta = h / 2;
  const scene_model::Model model = scene_model::Model(scene_model::parse_scene(kDrivenRotor, "driven.pbtxt").description());
  ASSERT_EQ(model.m(), 1);
  for (const char* method : {"staggered", "staggered-position"}) {
    const bool position = std::string(method) == "staggered-position";
    for (const double eps : {0.0, 1e-4}) {
      const VectorXd q0 = model.initial_q(), v0 = model.initial_v();
      const scene_model::InitialState init = scene_model::consistent_initial_state(model, q0, v0, 0.0);
      dynamics::Integrator integ(model, h, 0.0);
      integ.init(q0, v0, init.a);
      const auto solver = make_solver(model, Settings{method, eps, h, 0.0});
      solver->init(q0, v0, init.lambda);
      double lambda_n = init.lambda[0], hl = init.lambda[0];
      for (std::int64_t step = 1; step <= 3; ++step) {
        const double t = static_cast<double>(step) * h, t_n = t - h;
        const double q = integ.q()[0], v = integ.v()[0], a = integ.a()[0];
        const PassOutput out = solver->pass(to_input(integ.predict(step, 1), step, t));
        const double qh = q + h * v + (h * h / 2) * a, hv = v + delta * a, hq = q + delta * v;
        const double w = hv + delta * driven::kInvMass * driven::Q(qh);
        const double A = eps + delta * delta * driven::kS;
        const double rhs = position ? eps * lambda_n - (q - driven::f(t_n)) + (qh - driven::f(t)) + (hq + delta * w - qh)
                                    : eps * hl + delta * (w + driven::phi_t(t));
        EXPECT_NEAR(A * out.lambda[0], rhs, 1e-10 * (std::abs(rhs) + A * std::abs(out.lambda[0])))
            << method << " eps " << eps << " step " << step << " lambda " << out.lambda[0];
        const dynamics::PassPoint after = integ.apply(out.f);
        if (!position && eps == 0.0) {
          EXPECT_NEAR(after.v[0] + driven::phi_t(t), 0.0, 1e-10) << "B v^{n+1} + dPhi/dt at step " << step;
        }
        integ.commit(VectorXd(), VectorXd(), VectorXd());
        (void)solver->commit(step, t, integ.q(), integ.v());
        hl = 2 * out.lambda[0] - hl;
        lambda_n = out.lambda[0];
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Nonholonomic row: the knife edge of scenes/knife_edge.pbtxt (METHOD.md section 3b):
// q = (x, y, theta), M = diag(1, 1, 0.1), Q = (m g sin(alpha), 0, 0) = (2.899053227347741, 0, 0),
// B = (-sin th, cos th, 0), g = -(cos th xd + sin th yd) thd.

class KnifeEdgeStep : public ::testing::TestWithParam<const char*> {};  // method

TEST_P(KnifeEdgeStep, LambdaSolvesTheNonholonomicEquation) {
  // Reference: (delta eps + delta^2 S) lambda = delta eps hl + delta^2 (B a_free + g), all at the
  // pass point (qh, vh) of predictor 1, hl = lambda^0 (staggered.cpp header; METHOD.md section 1
  // times delta). Both methods use this row form. Later steps: hl^n = 2 lambda^n - hl^{n-1}.
  const double h = 0.01, delta = h / 2;
  const scene_model::Model model = load_model("scenes/knife_edge.pbtxt");
  Eigen::Vector3d inv_mass(1.0, 1.0, 10.0), Q(2.899053227347741, 0.0, 0.0);
  const VectorXd a_free = inv_mass.cwiseProduct(Q);
  auto B_of = [](const VectorXd& q) {
    MatrixXd out(1, 3);
    out << -std::sin(q[2]), std::cos(q[2]), 0.0;
    return out;
  };
  auto g_of = [](const VectorXd& q, const VectorXd& v) {
    return -(std::cos(q[2]) * v[0] + std::sin(q[2]) * v[1]) * v[2];
  };
  for (const double eps : {1e-8, 1e-3}) {
    // A sliding, turning state off the constraint (B v = -0.0197 m/s).
    VectorXd q0(3), v0(3);
    q0 << 0.1, -0.05, 0.3;
    v0 << 0.2, 0.1, 2.0;
    const scene_model::InitialState init = scene_model::consistent_initial_state(model, q0, v0, 0.0);
    dynamics::Integrator integ(model, h, 0.0);
    integ.init(q0, v0, init.a);
    const auto solver = make_solver(model, Settings{GetParam(), eps, h, 0.0});
    solver->init(q0, v0, init.lambda);
    VectorXd hl = init.lambda;
    for (std::int64_t step = 1; step <= 3; ++step) {
      const VectorXd q = integ.q(), v = integ.v(), a = integ.a();
      const PassOutput out = solver->pass(to_input(integ.predict(step, 1), step, static_cast<double>(step) * h));
      const Point ref = predictor1(q, v, a, a_free, h);
      const MatrixXd B = B_of(ref.qh);
      const MatrixXd S = B * inv_mass.asDiagonal() * B.transpose();
      const MatrixXd A = delta * eps * MatrixXd::Identity(1, 1) + delta * delta * S;
      VectorXd rhs(1);
      rhs[0] = delta * eps * hl[0] + delta * delta * ((B * a_free)(0) + g_of(ref.qh, ref.vh));
      EXPECT_LE(relative_residual(A, out.lambda, rhs), 1e-10)
          << "eps " << eps << " step " << step << " lambda = " << out.lambda.transpose() << " rhs " << rhs.transpose();
      (void)integ.apply(out.f);
      integ.commit(VectorXd(), VectorXd(), VectorXd());
      (void)solver->commit(step, static_cast<double>(step) * h, integ.q(), integ.v());
      hl = 2 * out.lambda - hl;  // lambda + delta lambda_d with lambda_d = (lambda - hl)/delta
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Methods, KnifeEdgeStep, ::testing::Values("staggered", "staggered-position"),
                         [](const ::testing::TestParamInfo<const char*>& param) {
                           return std::string(param.index == 0 ? "Literal" : "Position");
                         });

// ---------------------------------------------------------------------------------------------
// make_solver's caller errors.

TEST(MakeSolver, RejectsUnknownMethodAndBadEps) {
  // Reference: solver.hpp: std::invalid_argument for an unknown method or eps < 0 (and h <= 0).
  const scene_model::Model model = load_model("scenes/pendulum.pbtxt");
  try {
    (void)make_solver(model, Settings{"baumgarte-eq19", 1e-6, 0.01, 0.0});
    ADD_FAILURE() << "an unknown method was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("baumgarte-eq19"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)make_solver(model, Settings{"staggered", -1e-12, 0.01, 0.0}), std::invalid_argument);
  EXPECT_THROW((void)make_solver(model, Settings{"staggered-position", -1.0, 0.01, 0.0}), std::invalid_argument);
  EXPECT_THROW((void)make_solver(model, Settings{"staggered", std::nan(""), 0.01, 0.0}), std::invalid_argument);
  EXPECT_THROW((void)make_solver(model, Settings{"staggered", 1e-6, 0.0, 0.0}), std::invalid_argument);
  // Every built-in method is accepted with valid settings; the staggered ones also with eps = 0.
  for (const std::string& method : methods()) {
    EXPECT_NO_THROW((void)make_solver(model, Settings{method, 1e-6, 0.01, 0.0})) << method;
  }
  for (const char* method : {"staggered", "staggered-position"}) {
    EXPECT_NO_THROW((void)make_solver(model, Settings{method, 0.0, 0.01, 0.0})) << method;
  }
}

TEST(StaggeredCallOrder, CommitWithoutPassThrows) {
  // Reference: solver.hpp call order (pass() before commit()) and init's size check (m = 1).
  const scene_model::Model model = load_model("scenes/pendulum.pbtxt");
  const auto solver = make_solver(model, Settings{"staggered", 1e-6, 0.01, 0.0});
  solver->init(model.initial_q(), model.initial_v(), VectorXd::Zero(1));
  EXPECT_THROW((void)solver->commit(1, 0.01, model.initial_q(), model.initial_v()), Error);
  EXPECT_THROW(solver->init(model.initial_q(), model.initial_v(), VectorXd::Zero(2)), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------
// Dependent rows: the pendulum's rod written twice (METHOD.md section 0, T13).

scene_model::Model duplicated_pendulum() {
  scene_model::LoadedScene loaded = scene_model::load_scene_file(test::source_path("scenes/pendulum.pbtxt"));
  scene::Constraint copy = loaded.scene.constraints(0);
  copy.set_name("rod_copy");
  *loaded.scene.add_constraints() = copy;
  return scene_model::Model(loaded.description());
}

// One literal step of the pendulum from 0.5 rad off the bottom, moving at 0.3 m/s (tangent).
PassOutput pendulum_step(const scene_model::Model& model, double eps, double h) {
  VectorXd q(2), v(2);
  q << std::sin(0.5), -std::cos(0.5);
  v << 0.3 * std::cos(0.5), 0.3 * std::sin(0.5);
  const scene_model::InitialState init = scene_model::consistent_initial_state(model, q, v, 0.0);
  dynamics::Integrator integ(model, h, 0.0);
  integ.init(q, v, init.a);
  const auto solver = make_solver(model, Settings{"staggered", eps, h, 0.0});
  solver->init(q, v, init.lambda);
  return solver->pass(to_input(integ.predict(1, 1), 1, h));
}

TEST(DependentRows, RegularizedSolveSplitsLambdaEqually) {
  // Reference: by symmetry the two rows carry equal multipliers; summing the two row equations
  // shows the pair acts as the single row with eps/2: lambda_1 + lambda_2 = lambda_single(eps/2),
  // solved here with the one-row pendulum scene. Tolerance: Cholesky of a matrix with
  // cond ~ delta^2 S / eps = 1e2 gives ~1e-14 relative; allowed 1e-9.
  const double eps = 1e-6, h = 0.01;
  const scene_model::Model model = duplicated_pendulum();
  ASSERT_EQ(model.m(), 2);
  const PassOutput out = pendulum_step(model, eps, h);
  ASSERT_EQ(out.lambda.size(), 2);
  EXPECT_NEAR(out.lambda[0], out.lambda[1], 1e-9 * std::abs(out.lambda[0])) << "lambda = " << out.lambda.transpose();
  const scene_model::Model single = load_model("scenes/pendulum.pbtxt");
  const PassOutput one = pendulum_step(single, eps / 2, h);
  EXPECT_NEAR(out.lambda.sum(), one.lambda[0], 1e-9 * std::abs(one.lambda[0]))
      << "pair " << out.lambda.transpose() << " single(eps/2) " << one.lambda[0];
  // The pair's force on the bob equals the single row's.
  EXPECT_LE((out.f - one.f).norm(), 1e-9 * one.f.norm()) << out.f.transpose() << " vs " << one.f.transpose();
}

TEST(DependentRows, ZeroEpsFailsCholeskyWithAClearError) {
  // Reference: METHOD.md section 5 item 7 / section 0: with eps = 0, eps I + delta^2 S is singular
  // for dependent rows and plain Cholesky must fail with a runtime error (stagger::Error).
  const scene_model::Model model = duplicated_pendulum();
  try {
    const PassOutput out = pendulum_step(model, 0.0, 0.01);
    ADD_FAILURE() << "eps = 0 with dependent rows solved: lambda = " << out.lambda.transpose();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::solver_failed) << e.what();
    EXPECT_EQ(e.step(), 1) << e.what();
    EXPECT_NE(std::string(e.what()).find("Cholesky"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace stagger::constraint
