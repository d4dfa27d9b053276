// condition_estimate (core/src/linalg.cpp): the closed forms for m = 1 and 2 agree
// with the symmetric eigensolver used above.
#include <cmath>
#include <limits>
#include <random>

#include <Eigen/Eigenvalues>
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

}  // namespace
}  // namespace stagger::constraint
