// condition_estimate (core/src/linalg.cpp): the closed forms for m = 1 and 2 agree
// with the symmetric eigensolver used above.
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCore>
#include <gtest/gtest.h>

#include "../../../core/src/linalg.hpp"

namespace stagger::constraint {
namespace {

double by_eigenvalues(const Eigen::MatrixXd& S) {
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(S, Eigen::EigenvaluesOnly);
  return eig.eigenvalues()[S.rows() - 1] / eig.eigenvalues()[0];
}

TEST(Linalg, ConditionClosedFormsMatchTheEigensolver) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    for (int m : {2, 3}) {
      Eigen::MatrixXd G(m, m);
      for (int i = 0; i < m * m; ++i) G.data()[i] = u(rng);
      const Eigen::MatrixXd S = G * G.transpose() + 1e-3 * Eigen::MatrixXd::Identity(m, m);
      EXPECT_NEAR(condition_estimate(S) / by_eigenvalues(S), 1.0, 1e-9) << "m " << m << " trial " << trial;
    }
  }
  EXPECT_EQ(condition_estimate(Eigen::MatrixXd::Constant(1, 1, 4.0)), 1.0);
  Eigen::MatrixXd singular(2, 2);
  singular << 1.0, 1.0, 1.0, 1.0;  // two copies of one row (the duplicated pendulum)
  EXPECT_EQ(condition_estimate(singular), std::numeric_limits<double>::infinity());
  Eigen::MatrixXd near(2, 2);
  near << 1.0, 1.0 - 1e-9, 1.0 - 1e-9, 1.0;
  EXPECT_NEAR(condition_estimate(near) / 2e9, 1.0, 1e-6);
}

// SchurAssembly against the expression it replaces, scale (B W B^T) + diag(d), evaluated by Eigen: the same
// matrix bit for bit (difference exactly 0) for random sparse B (explicit zeros and empty rows included), at
// new values in the same pattern (in place) and after the pattern changes (rebuilt, and said so).
TEST(Linalg, SchurAssemblyIsEigensProductBitForBit) {
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::bernoulli_distribution entry(0.15);
  SchurAssembly schur;
  for (int trial = 0; trial < 12; ++trial) {
    const int m = 30 + trial / 4, n = 50;  // three patterns, each met four times in a row
    std::mt19937 pattern_rng(static_cast<unsigned>(m));
    std::vector<Eigen::Triplet<double>> triplets;
    for (int i = 0; i < m; ++i) {
      if (i == 7) continue;  // a row without entries: its diagonal is d alone
      for (int k = 0; k < n; ++k) {
        if (entry(pattern_rng)) triplets.emplace_back(i, k, i == 3 ? 0.0 : u(rng));  // row 3: explicit zeros
      }
    }
    Eigen::SparseMatrix<double> B(m, n);
    B.setFromTriplets(triplets.begin(), triplets.end());
    Eigen::VectorXd w(n), d(m);
    for (int k = 0; k < n; ++k) w[k] = 0.5 + 0.5 * (u(rng) + 1.0);
    for (int i = 0; i < m; ++i) d[i] = 1e-3 * (u(rng) + 1.5);
    const double scale = 2.5e-7 * (1.0 + 0.1 * trial);
    Eigen::SparseMatrix<double> expected = scale * (B * w.asDiagonal() * B.transpose());
    for (int i = 0; i < m; ++i) expected.coeffRef(i, i) += d[i];
    const Eigen::SparseMatrix<double>& A = schur.compute(B, w, scale, d);
    EXPECT_EQ(schur.rebuilt(), trial % 4 == 0) << "trial " << trial;
    EXPECT_EQ((Eigen::MatrixXd(A) - Eigen::MatrixXd(expected)).cwiseAbs().maxCoeff(), 0.0) << "trial " << trial;
    EXPECT_GT(Eigen::MatrixXd(A).cwiseAbs().maxCoeff(), 1e-3) << "trial " << trial;
  }
}

}  // namespace
}  // namespace stagger::constraint
