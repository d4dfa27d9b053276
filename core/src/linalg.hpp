// Internal: plain Cholesky solves with diagnostics, and the condition of S.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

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

/// Throws stagger::Error(solver_failed) naming the first non-finite entry of lambda.
void require_finite(const Eigen::VectorXd& lambda, const std::vector<std::string>& row_names, std::int64_t step,
                    double t);

}  // namespace stagger::constraint
