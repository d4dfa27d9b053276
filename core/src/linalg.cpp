#include "linalg.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <Eigen/Eigenvalues>

#include "stagger_core/error.hpp"

namespace stagger::constraint {

bool SchurAssembly::same_pattern(const Eigen::SparseMatrix<double>& B) const {
  if (B.rows() != rows_ || B.cols() != cols_ || !B.isCompressed()) return false;
  const auto n = static_cast<std::size_t>(B.cols());
  const auto nnz = static_cast<std::size_t>(B.nonZeros());
  return inner_.size() == nnz && std::equal(outer_.begin(), outer_.end(), B.outerIndexPtr(), B.outerIndexPtr() + n + 1) &&
         std::equal(inner_.begin(), inner_.end(), B.innerIndexPtr(), B.innerIndexPtr() + nnz);
}

void SchurAssembly::build(const Eigen::SparseMatrix<double>& B) {
  const Eigen::Index m = B.rows(), n = B.cols();
  const int* outer = B.outerIndexPtr();
  const int* inner = B.innerIndexPtr();
  std::vector<Eigen::Triplet<double>> pattern;
  for (Eigen::Index i = 0; i < m; ++i) pattern.emplace_back(static_cast<int>(i), static_cast<int>(i), 0.0);
  for (Eigen::Index k = 0; k < n; ++k) {
    for (int p = outer[k]; p < outer[k + 1]; ++p) {
      for (int r = outer[k]; r < outer[k + 1]; ++r) pattern.emplace_back(inner[p], inner[r], 0.0);
    }
  }
  A_.resize(m, m);
  A_.setFromTriplets(pattern.begin(), pattern.end());
  A_.makeCompressed();
  auto index_of = [&](int i, int j) {
    const int* begin = A_.innerIndexPtr() + A_.outerIndexPtr()[j];
    const int* end = A_.innerIndexPtr() + A_.outerIndexPtr()[j + 1];
    return static_cast<int>(std::lower_bound(begin, end, i) - A_.innerIndexPtr());
  };
  slot_.clear();
  for (Eigen::Index k = 0; k < n; ++k) {
    for (int p = outer[k]; p < outer[k + 1]; ++p) {
      for (int r = outer[k]; r < outer[k + 1]; ++r) slot_.push_back(index_of(inner[p], inner[r]));  // A(i_p, i_r)
    }
  }
  diag_.resize(static_cast<std::size_t>(m));
  for (Eigen::Index i = 0; i < m; ++i) diag_[static_cast<std::size_t>(i)] = index_of(static_cast<int>(i), static_cast<int>(i));
  outer_.assign(outer, outer + n + 1);
  inner_.assign(inner, inner + B.nonZeros());
  rows_ = m;
  cols_ = n;
}

const Eigen::SparseMatrix<double>& SchurAssembly::compute(const Eigen::SparseMatrix<double>& B, const Eigen::VectorXd& w,
                                                          double scale, const Eigen::VectorXd& d) {
  rebuilt_ = !same_pattern(B);
  if (rebuilt_) {
    if (!B.isCompressed()) {
      Eigen::SparseMatrix<double> compressed = B;
      compressed.makeCompressed();
      return compute(compressed, w, scale, d);
    }
    build(B);
  }
  double* a = A_.valuePtr();
  std::fill(a, a + A_.nonZeros(), 0.0);
  const double* b = B.valuePtr();
  const int* outer = B.outerIndexPtr();
  std::size_t s = 0;
  for (Eigen::Index k = 0; k < B.cols(); ++k) {
    for (int p = outer[k]; p < outer[k + 1]; ++p) {
      const double x = b[p] * w[k];
      for (int r = outer[k]; r < outer[k + 1]; ++r) a[slot_[s++]] += x * b[r];
    }
  }
  for (Eigen::Index j = 0; j < A_.nonZeros(); ++j) a[j] = scale * a[j];
  for (std::size_t i = 0; i < diag_.size(); ++i) a[diag_[i]] += d[static_cast<Eigen::Index>(i)];
  return A_;
}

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
