// The sparse path (m > kDenseMaxRows): B_sparse equals the dense B, and a staggered pass and the
// consistent initial state solved with sparse Cholesky equal independent dense solves.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "scene_io/scene.hpp"
#include "stagger_core/integrator.hpp"
#include "stagger_core/model.hpp"
#include "stagger_core/solver.hpp"

namespace stagger::constraint {
namespace {

TEST(Sparse, ChainJacobianMatchesDense) {
  const auto loaded = scene_model::chain_scene(100);  // n = 200, m = 100 > kDenseMaxRows
  const scene_model::Model model(loaded.description());
  ASSERT_GT(model.m(), scene_model::kDenseMaxRows);
  Eigen::VectorXd q = model.initial_q() + 1e-3 * Eigen::VectorXd::LinSpaced(model.n(), -1.0, 1.0);
  const Eigen::MatrixXd dense = model.B(q, 0.0);
  const Eigen::MatrixXd sparse = Eigen::MatrixXd(model.B_sparse(q, 0.0));
  EXPECT_EQ((dense - sparse).cwiseAbs().maxCoeff(), 0.0);  // the same entries, summed the same way
  // A chain: S is tridiagonal.
  const Eigen::MatrixXd S = scene_model::schur(model, dense);
  for (int i = 0; i < model.m(); ++i) {
    for (int j = 0; j < model.m(); ++j) {
      if (std::abs(i - j) > 1) {
        EXPECT_EQ(S(i, j), 0.0) << i << "," << j;
      }
    }
  }
}

TEST(Sparse, StaggeredPassMatchesDenseSolve) {
  const auto loaded = scene_model::chain_scene(100);
  const scene_model::Model model(loaded.description());
  const double h = 1e-3, delta = h / 2, eps = 1e-8;
  const Eigen::VectorXd q0 = model.initial_q(), v0 = model.initial_v();
  const auto init = scene_model::consistent_initial_state(model, q0, v0, 0.0);
  dynamics::Integrator integrator(model, h, 0.0);
  integrator.init(q0, v0, init.a);
  Settings settings;
  settings.method = "staggered";
  settings.eps = eps;
  settings.h = h;
  auto solver = make_solver(model, settings);
  solver->init(q0, v0, init.lambda);
  const dynamics::PassPoint p = integrator.predict(1, 1);
  PassInput in{1, h, p.q, p.v, p.w, p.hq, p.a_free};
  const PassOutput out = solver->pass(in);
  // Independent dense solve of Eq. (31): (eps I + delta^2 S) lambda = eps hl + delta B w, hl = lambda0.
  const Eigen::MatrixXd B = model.B(p.q, h);
  Eigen::MatrixXd A = delta * delta * scene_model::schur(model, B);
  A.diagonal().array() += eps;
  const Eigen::VectorXd expected = A.ldlt().solve(eps * init.lambda + delta * B * p.w);
  EXPECT_LE((out.lambda - expected).norm(), 1e-10 * expected.norm()) << "sparse and dense lambda differ";
  EXPECT_LE((out.f - B.transpose() * expected).norm(), 1e-10 * (B.transpose() * expected).norm());
}

TEST(Sparse, InitialStateMatchesDense) {
  const auto loaded = scene_model::chain_scene(100);
  const scene_model::Model model(loaded.description());
  const Eigen::VectorXd q = model.initial_q(), v = model.initial_v();
  const auto s = scene_model::consistent_initial_state(model, q, v, 0.0);
  const Eigen::MatrixXd B = model.B(q, 0.0);
  const Eigen::MatrixXd S = scene_model::schur(model, B);
  const Eigen::VectorXd Q = model.Q(q, v, 0.0);
  const Eigen::VectorXd lambda = S.ldlt().solve(B * model.inv_mass().cwiseProduct(Q) + model.g(q, v, 0.0));
  EXPECT_LE((s.lambda - lambda).norm(), 1e-9 * lambda.norm());
  // Index-1 consistency: B a + g = 0.
  EXPECT_LE((B * s.a + model.g(q, v, 0.0)).lpNorm<Eigen::Infinity>(), 1e-8);
}

}  // namespace
}  // namespace stagger::constraint

namespace stagger::constraint {
namespace {

// The generated closed loop: N + 1 rows on 2N coordinates, the initial state on the constraints
// to rounding (positions on a half circle, equal chords), and the sparse initial state consistent.
TEST(Sparse, LoopSceneIsConsistent) {
  const auto loaded = scene_model::loop_scene(200);
  const scene_model::Model model(loaded.description());
  EXPECT_EQ(model.n(), 400);
  EXPECT_EQ(model.m(), 201);
  const Eigen::VectorXd q = model.initial_q(), v = model.initial_v();
  EXPECT_LE(model.phi(q, v, 0.0).lpNorm<Eigen::Infinity>(), 1e-15);  // rows in m^2 of links 1.6e-2 m long
  const auto s = scene_model::consistent_initial_state(model, q, v, 0.0);
  EXPECT_LE((model.B_sparse(q, 0.0) * s.a + model.g(q, v, 0.0)).lpNorm<Eigen::Infinity>(), 1e-9);
  // Hanging under gravity, every link is in tension: lambda > 0 (M a = Q - B^T lambda, Phi = d^2 - L^2).
  EXPECT_GT(s.lambda.minCoeff(), 0.0);
}

}  // namespace
}  // namespace stagger::constraint
