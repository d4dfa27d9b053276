#include "linalg.hpp"

#include <cmath>
#include <limits>
#include <sstream>

#include <Eigen/Eigenvalues>

#include "stagger_core/error.hpp"

namespace stagger::constraint {

double condition_estimate(const Eigen::MatrixXd& S) {
  if (S.rows() == 0 || S.rows() > kConditionMaxRows) return 0.0;
  const double inf = std::numeric_limits<double>::infinity();
  if (S.rows() == 1) return S(0, 0) > 0.0 ? 1.0 : inf;
  if (S.rows() == 2) {
    // Closed form for a symmetric 2 x 2: mean +- sqrt(((a - d) / 2)^2 + b^2), no allocation.
    const double mean = 0.5 * (S(0, 0) + S(1, 1)), half = 0.5 * (S(0, 0) - S(1, 1));
    const double radius = std::hypot(half, 0.5 * (S(0, 1) + S(1, 0)));
    const double lo = mean - radius, hi = mean + radius;
    return lo > 0.0 ? hi / lo : inf;
  }
  // The 2-norm condition number from the eigenvalues of the symmetric S (small m only).
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(S, Eigen::EigenvaluesOnly);
  const double lo = eig.eigenvalues()[0], hi = eig.eigenvalues()[S.rows() - 1];
  return lo > 0.0 ? hi / lo : std::numeric_limits<double>::infinity();
}

Eigen::LLT<Eigen::MatrixXd> factor_or_throw(const Eigen::MatrixXd& A, const std::string& what,
                                            const std::vector<std::string>& row_names, std::int64_t step, double t) {
  Eigen::LLT<Eigen::MatrixXd> llt(A);
  if (llt.info() == Eigen::Success) return llt;
  std::ostringstream msg;
  msg << "constraint module: plain Cholesky of " << what << " failed: the matrix is singular or not positive definite";
  if (A.rows() <= kConditionMaxRows) {
    // The rows that take part in the (near) null space: the eigenvector of the smallest eigenvalue.
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(A);
    const Eigen::VectorXd& values = eig.eigenvalues();
    const Eigen::VectorXd null = eig.eigenvectors().col(0);
    const double cond = values[0] > 0 ? values[values.size() - 1] / values[0] : std::numeric_limits<double>::infinity();
    msg << " (cond " << cond << ", smallest eigenvalue " << values[0] << "); dependent rows:";
    for (Eigen::Index i = 0; i < null.size(); ++i) {
      if (std::abs(null[i]) > 0.1) msg << " '" << row_names[static_cast<std::size_t>(i)] << "'";
    }
  }
  throw Error(ErrorCode::solver_failed, msg.str(), step, t);
}

void require_finite(const Eigen::VectorXd& lambda, const std::vector<std::string>& row_names, std::int64_t step,
                    double t) {
  for (Eigen::Index i = 0; i < lambda.size(); ++i) {
    if (!std::isfinite(lambda[i])) {
      std::ostringstream msg;
      msg << "constraint module: lambda of row '" << row_names[static_cast<std::size_t>(i)] << "' = " << lambda[i]
          << " is not finite";
      throw Error(ErrorCode::solver_failed, msg.str(), step, t);
    }
  }
}

}  // namespace stagger::constraint
