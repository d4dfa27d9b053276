// Internal: plain Cholesky solves with diagnostics, and the condition of S.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/SparseCore>

#include "stagger_core/model.hpp"

namespace stagger::constraint {

/// cond_2(S) = largest / smallest eigenvalue; infinity where S is not positive definite.
/// Computed only for m <= kConditionMaxRows (else 0: not computed).
inline constexpr int kConditionMaxRows = scene_model::kDenseMaxRows;
double condition_estimate(const Eigen::MatrixXd& S);

/// Factors A (SPD) by plain Cholesky. On failure throws stagger::Error(solver_failed) naming
/// `what`, the step, t, the condition estimate and the rows of A's near-null space.
Eigen::LLT<Eigen::MatrixXd> factor_or_throw(const Eigen::MatrixXd& A, const std::string& what,
                                            const std::vector<std::string>& row_names, std::int64_t step,
                                            double t);

/// A = scale (B diag(w) B^T) + diag(d) (m x m, both triangles) for a sparse B, into a kept pattern: the
/// symbolic product is made when B's pattern changes (its size or the indices of its nonzeros), and every other
/// call only sums products of B's values in place (no allocation). The sums run in the order Eigen's
/// `scale * (B * w.asDiagonal() * B.transpose())` runs them, term (B_ik w_k) B_jk over k ascending, so A is the
/// same matrix bit for bit, with the diagonal of every row present (+ d_i).
class SchurAssembly {
 public:
  const Eigen::SparseMatrix<double>& compute(const Eigen::SparseMatrix<double>& B, const Eigen::VectorXd& w, double scale,
                                             const Eigen::VectorXd& d);
  /// True when the last compute made the pattern anew (a factorization's analysis is then stale too).
  bool rebuilt() const { return rebuilt_; }

 private:
  bool same_pattern(const Eigen::SparseMatrix<double>& B) const;
  void build(const Eigen::SparseMatrix<double>& B);
  Eigen::SparseMatrix<double> A_;
  std::vector<int> outer_, inner_;  // B's pattern
  std::vector<int> slot_;           // per pair (p, r) of one column of B, in loop order: the index in A's values
  std::vector<int> diag_;           // the index of A(i, i)
  Eigen::Index rows_ = -1, cols_ = -1;
  bool rebuilt_ = false;
};

/// Throws stagger::Error(solver_failed) naming the first non-finite entry of lambda.
void require_finite(const Eigen::VectorXd& lambda, const std::vector<std::string>& row_names, std::int64_t step,
                    double t);

}  // namespace stagger::constraint
