// The staggered lambda equation, Park and Chiou (1988) Eqs. (26)-(31), discretized by the
// trapezoid (METHOD.md section 1; delta = h/2; S = B M^-1 B^T, B and Phi at the pass point qh):
//   holonomic, literal (Eq. 31):
//     (eps I + delta^2 S) lambda = eps hl + delta B w + delta dPhi/dt,   hl = lambda^n + delta lambda_d^n
//   holonomic, position-consistent (eps Delta lambda = Delta Phi, Phi linearized at qh):
//     (eps I + delta^2 S) lambda = eps lambda^n - Phi^n + Phi(qh) + B (hq + delta w - qh)
//   nonholonomic (Eq. 26), both variants, row scaled by delta to keep the matrix symmetric:
//     (delta eps I + delta^2 S) lambda = delta eps hl + delta^2 (B a_free + g)
// The iteration matrix D + delta^2 S is factored by Cholesky (never S^-1); lambda_d = (lambda - hl)/delta.
#include <cmath>
#include <sstream>
#include <stdexcept>

#include <Eigen/Cholesky>

#include "solvers.hpp"
#include "stagger/error.hpp"

namespace stagger::constraint {

namespace {

class Staggered final : public Solver {
 public:
  Staggered(const scene_model::Model& model, const Settings& s, bool position)
      : model_(model), eps_(s.eps), delta_(0.5 * s.h), t0_(s.t0), position_(position) {}

  void init(const Eigen::VectorXd& q, const Eigen::VectorXd& v, const Eigen::VectorXd& lambda) override {
    require_size("Staggered::init", "lambda", lambda.size(), model_.m());
    lambda_ = lambda;
    lambda_d_ = Eigen::VectorXd::Zero(model_.m());  // consistent: eps lambda_d = B v = 0
    phi_ = model_.phi(q, v, t0_);
  }

  PassOutput pass(const PassInput& in) override {
    const int m = model_.m();
    const auto& nh = model_.nonholonomic_rows();
    const Eigen::MatrixXd B = model_.B(in.q, in.t);
    const Eigen::VectorXd hl = lambda_ + delta_ * lambda_d_;
    Eigen::MatrixXd A = (delta_ * delta_) * scene_model::schur(model_, B);
    Eigen::VectorXd rhs(m);
    Eigen::VectorXd Bw = B * in.w;
    Eigen::VectorXd phi_h, free_shift, g, phi_t;
    if (position_) {
      phi_h = model_.phi(in.q, in.v, in.t);
      free_shift = B * (in.hq + delta_ * in.w - in.q);
    } else {
      phi_t = model_.phi_t(in.q, in.t);
    }
    if (model_.has_nonholonomic()) g = model_.g(in.q, in.v, in.t);
    for (int i = 0; i < m; ++i) {
      if (nh[i]) {
        A(i, i) += delta_ * eps_;
        rhs[i] = delta_ * eps_ * hl[i] + delta_ * delta_ * (B.row(i).dot(in.a_free) + g[i]);
      } else if (position_) {
        A(i, i) += eps_;
        rhs[i] = eps_ * lambda_[i] - phi_[i] + phi_h[i] + free_shift[i];
      } else {
        A(i, i) += eps_;
        rhs[i] = eps_ * hl[i] + delta_ * (Bw[i] + phi_t[i]);
      }
    }
    const Eigen::LLT<Eigen::MatrixXd> llt(A);
    if (llt.info() != Eigen::Success) {
      std::ostringstream msg;
      msg << "constraint module: Cholesky of eps*I + delta^2*S failed (not positive definite; eps = " << eps_
          << ", min diag = " << A.diagonal().minCoeff() << "): dependent constraint rows need eps > 0";
      throw Error(ErrorCode::solver_failed, msg.str(), in.step, in.t);
    }
    PassOutput out;
    out.lambda = llt.solve(rhs);
    require_finite(out.lambda, in.step, in.t);
    out.f = B.transpose() * out.lambda;
    hl_ = hl;
    lambda_pass_ = out.lambda;
    return out;
  }

  CommitOutput commit(std::int64_t step, double t, const Eigen::VectorXd& q, const Eigen::VectorXd& v) override {
    if (lambda_pass_.size() != model_.m()) {
      throw Error(ErrorCode::bad_message, "ConCommit without a pass in this step", step, t);
    }
    lambda_d_ = (lambda_pass_ - hl_) / delta_;
    lambda_ = lambda_pass_;
    phi_ = model_.phi(q, v, t);
    lambda_pass_.resize(0);
    return {};
  }


 private:
  static void require_finite(const Eigen::VectorXd& lambda, std::int64_t step, double t) {
    for (Eigen::Index i = 0; i < lambda.size(); ++i) {
      if (!std::isfinite(lambda[i])) {
        std::ostringstream msg;
        msg << "constraint module: lambda[" << i << "] = " << lambda[i] << " is not finite";
        throw Error(ErrorCode::solver_failed, msg.str(), step, t);
      }
    }
  }

  const scene_model::Model& model_;
  double eps_, delta_, t0_;
  bool position_;
  Eigen::VectorXd lambda_, lambda_d_, phi_;  // committed at step n
  Eigen::VectorXd hl_, lambda_pass_;         // of the step in progress
};

}  // namespace

std::unique_ptr<Solver> make_staggered(const scene_model::Model& model, const Settings& settings, bool position) {
  return std::make_unique<Staggered>(model, settings, position);
}

}  // namespace stagger::constraint
