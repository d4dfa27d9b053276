// The sparse path (m > kDenseMaxRows): B_sparse equals the dense B, and a staggered pass and the
// consistent initial state solved with sparse Cholesky equal independent dense solves.
#include <algorithm>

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

double largest_difference(const Eigen::SparseMatrix<double>& a, const Eigen::SparseMatrix<double>& b) {
  EXPECT_EQ(a.rows(), b.rows());
  EXPECT_EQ(a.cols(), b.cols());
  if (a.rows() != b.rows() || a.cols() != b.cols()) return 1.0;
  return (Eigen::MatrixXd(a) - Eigen::MatrixXd(b)).cwiseAbs().maxCoeff();
}

TEST(Sparse, JacobianWorkspaceKeepsThePatternAndGivesTheSameMatrix) {
  // Reference: Model::B_sparse (triplets summed by Eigen) at the same (q, t). The workspace must give the
  // same matrix bit for bit (difference exactly 0) at new configurations of the same scene (values in place),
  // and when another scene's elements write another pattern into it (rebuilt): a planar chain and a spatial one.
  const auto planar = scene_model::chain_scene(100);
  const auto spatial = scene_model::chain3d_scene(30);  // m = 90 > kDenseMaxRows, 4 entries per point row and body
  const scene_model::Model a(planar.description()), b(spatial.description());
  scene_model::Model::SparseWorkspace ws;
  for (int k = 0; k < 6; ++k) {
    const scene_model::Model& model = k % 3 == 2 ? b : a;
    Eigen::VectorXd q;
    model.integrate(model.initial_q(), 0.01 * k * Eigen::VectorXd::LinSpaced(model.n(), -1.0, 1.0), q);
    const Eigen::SparseMatrix<double> fresh = model.B_sparse(q, 0.1 * k);
    const Eigen::SparseMatrix<double>& kept = model.B_sparse(q, 0.1 * k, ws);
    EXPECT_EQ(largest_difference(kept, fresh), 0.0) << "call " << k;
    EXPECT_EQ(kept.nonZeros(), fresh.nonZeros()) << "call " << k;
    EXPECT_GT(Eigen::MatrixXd(fresh).cwiseAbs().maxCoeff(), 0.01);  // not an empty matrix
  }
  EXPECT_EQ(ws.builds(), 4);  // calls 0, 2, 3, 5 change the scene; 1 and 4 write in place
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

TEST(Sparse, ProjectedCommitMatchesDenseProjections) {
  // staggered-projected's commit on a large spatial scene (chain3d:30, m = 90 > kDenseMaxRows: the sparse
  // projections) from a configuration 1e-4 off the rows. Reference: the projections of docs/method.md 5.8
  // written out densely here: up to 3 Newton steps q (+)= -M^-1 B^T mu, (S + eps_p I) mu = Phi (eps_p = max(eps,
  // 1e-8 max diag S)), then v -= M^-1 B^T nu, (S + eps_p I) nu = B v. They must agree to rounding (1e-10 relative;
  // measured 1e-15), and the outcome must be on the rows: |Phi| <= 1e-12 m, |B v| down by 1e6 or more.
  const auto loaded = scene_model::chain3d_scene(30);
  const scene_model::Model model(loaded.description());
  ASSERT_GT(model.m(), scene_model::kDenseMaxRows);
  const double h = 1e-3, eps = 1e-8;
  const Eigen::VectorXd q0 = model.initial_q(), v0 = model.initial_v();
  const auto init = scene_model::consistent_initial_state(model, q0, v0, 0.0);
  Settings settings;
  settings.method = "staggered-projected";
  settings.eps = eps;
  settings.h = h;
  auto solver = make_solver(model, settings);
  solver->init(q0, v0, init.lambda);
  dynamics::Integrator integrator(model, h, 0.0);
  integrator.init(q0, v0, init.a);
  const dynamics::PassPoint p = integrator.predict(1, 1);
  (void)solver->pass(PassInput{1, h, p.q, p.v, p.w, p.hq, p.a_free});
  Eigen::VectorXd q;
  model.integrate(p.q, 1e-4 * Eigen::VectorXd::LinSpaced(model.n(), -1.0, 1.0), q);
  const Eigen::VectorXd v = p.v + 1e-3 * Eigen::VectorXd::LinSpaced(model.n(), 1.0, -1.0);
  const CommitOutput out = solver->commit(1, h, q, v);
  // The dense reference.
  const Eigen::VectorXd& Minv = model.inv_mass();
  auto solve = [&](const Eigen::MatrixXd& B, const Eigen::VectorXd& rhs) {
    Eigen::MatrixXd S = scene_model::schur(model, B);
    S.diagonal().array() += std::max(eps, 1e-8 * S.diagonal().maxCoeff());
    return Eigen::VectorXd(S.llt().solve(rhs));
  };
  Eigen::VectorXd qr = q, vr = v;
  int iterations = 0;
  for (int j = 0; j < 3; ++j) {
    const Eigen::VectorXd P = model.phi(qr, vr, h);
    if (P.lpNorm<Eigen::Infinity>() <= 1e-12) break;
    const Eigen::MatrixXd B = model.B(qr, h);
    model.integrate(qr, -Minv.cwiseProduct(B.transpose() * solve(B, P)), qr);
    ++iterations;
  }
  const Eigen::MatrixXd B = model.B(qr, h);
  vr -= Minv.cwiseProduct(B.transpose() * solve(B, B * vr));
  const Eigen::VectorXd dq = model.difference(qr, q), dv = vr - v;
  EXPECT_EQ(out.projection_iterations, iterations);
  EXPECT_GE(iterations, 2);
  EXPECT_LE((out.dq - dq).lpNorm<Eigen::Infinity>(), 1e-10 * dq.lpNorm<Eigen::Infinity>());
  EXPECT_LE((out.dv - dv).lpNorm<Eigen::Infinity>(), 1e-10 * dv.lpNorm<Eigen::Infinity>());
  Eigen::VectorXd q1;
  model.integrate(q, out.dq, q1);
  EXPECT_LE(model.phi(q1, v + out.dv, h).lpNorm<Eigen::Infinity>(), 1e-12);
  // The regularized velocity projection leaves eps_p nu: B v falls by the factor eps_p / (s + eps_p), ~1e-8.
  const double rate_before = (model.B(q1, h) * v).lpNorm<Eigen::Infinity>();
  EXPECT_LE((model.B(q1, h) * (v + out.dv)).lpNorm<Eigen::Infinity>(), 1e-6 * rate_before);
  EXPECT_GE(dq.lpNorm<Eigen::Infinity>(), 1e-5);  // the projection moved q: not a vacuous comparison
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
