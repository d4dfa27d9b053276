// Baumgarte stabilization through the same modules (METHOD.md section 1; delta = h/2):
//   baumgarte (integro-differential, Eq. 14 with the corrected Eq. 19), holonomic rows:
//     I^{n+1} = I^n + delta (Phi^n + Phi(qh)),
//     delta S lambda = B w + dPhi/dt + 2 gamma Phi(qh) + gamma^2 I^{n+1}
//     (enforces B v^{n+1} + dPhi/dt + 2 gamma Phi + gamma^2 int Phi = 0 at t_{n+1});
//   baumgarte2 (Phi_dd + 2 alpha Phi_d + beta^2 Phi = 0 at t_{n+1}), holonomic rows:
//     S lambda = B M^-1 Q + g + 2 alpha (B vh + dPhi/dt) + beta^2 Phi(qh);
//   nonholonomic rows, both (Eq. 12, gain gamma resp. alpha): S lambda = B M^-1 Q + g + gain Phi.
// S is factored by plain Cholesky as the paper describes: where it is singular the run stops and
// says so (condition, step, rows); it never switches to a pivoting factorization.
#include <cmath>

#include "linalg.hpp"
#include "solvers.hpp"
#include "stagger_core/error.hpp"

namespace stagger::constraint {

namespace {

class Baumgarte final : public Solver {
 public:
  Baumgarte(const scene_model::Model& model, const Settings& s, bool second_order)
      : model_(model), delta_(0.5 * s.h), t0_(s.t0), second_order_(second_order), gamma_(s.gamma),
        alpha_(s.alpha), beta_(s.beta) {}

  void init(const Eigen::VectorXd& q, const Eigen::VectorXd& v, const Eigen::VectorXd& lambda) override {
    require_size("Baumgarte::init", "lambda", lambda.size(), model_.m());
    phi_ = model_.phi(q, v, t0_);
    integral_ = Eigen::VectorXd::Zero(model_.m());
  }

  PassOutput pass(const PassInput& in) override {
    const int m = model_.m();
    const auto& nh = model_.nonholonomic_rows();
    const Eigen::MatrixXd B = model_.B(in.q, in.t);
    const Eigen::MatrixXd S = scene_model::schur(model_, B);
    const Eigen::VectorXd phi_h = model_.phi(in.q, in.v, in.t);
    const Eigen::VectorXd phi_t = model_.phi_t(in.q, in.t);
    const Eigen::VectorXd g = model_.g(in.q, in.v, in.t);
    const Eigen::VectorXd free_acc = B * in.a_free + g;  // B M^-1 Q + g
    Eigen::VectorXd rhs(m);
    Eigen::MatrixXd A = S;
    if (second_order_) {
      const Eigen::VectorXd rate = B * in.v + phi_t;
      for (int i = 0; i < m; ++i) {
        rhs[i] = nh[i] ? free_acc[i] + alpha_ * phi_h[i]
                       : free_acc[i] + 2.0 * alpha_ * rate[i] + beta_ * beta_ * phi_h[i];
      }
    } else {
      // Rows in delta-scaled form: delta S lambda = ...; nonholonomic rows multiplied by delta.
      A *= delta_;
      integral_pass_ = integral_ + delta_ * (phi_ + phi_h);
      const Eigen::VectorXd Bw = B * in.w;
      for (int i = 0; i < m; ++i) {
        rhs[i] = nh[i] ? delta_ * (free_acc[i] + gamma_ * phi_h[i])
                       : Bw[i] + phi_t[i] + 2.0 * gamma_ * phi_h[i] + gamma_ * gamma_ * integral_pass_[i];
      }
    }
    PassOutput out;
    out.lambda = factor_or_throw(A, second_order_ ? "S" : "delta*S", model_.row_names(), in.step, in.t).solve(rhs);
    require_finite(out.lambda, model_.row_names(), in.step, in.t);
    out.f = B.transpose() * out.lambda;
    out.cond_s = condition_estimate(S);
    passed_ = true;
    return out;
  }

  CommitOutput commit(std::int64_t step, double t, const Eigen::VectorXd& q, const Eigen::VectorXd& v) override {
    if (!passed_) throw Error(ErrorCode::bad_message, "ConCommit without a pass in this step", step, t);
    const Eigen::VectorXd phi = model_.phi(q, v, t);
    integral_ += delta_ * (phi_ + phi);  // the trapezoid, at the committed q^{n+1}
    phi_ = phi;
    passed_ = false;
    return {};
  }

  void remap(const std::vector<int>& old_of_new, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
             double t) override {
    integral_ = remap_rows(integral_, old_of_new);
    phi_ = model_.phi(q, v, t);
  }

  std::vector<double> save() const override {
    std::vector<double> out;
    pack(out, phi_);
    pack(out, integral_);
    return out;
  }
  void restore(const std::vector<double>& state) override {
    std::size_t at = 0;
    phi_ = unpack(state, at);
    integral_ = unpack(state, at);
  }

 private:
  const scene_model::Model& model_;
  double delta_, t0_;

 public:
  void set_step(double h) override { delta_ = 0.5 * h; }

 private:
  bool second_order_;
  double gamma_, alpha_, beta_;
  Eigen::VectorXd phi_, integral_;  // Phi^n and int_0^{t_n} Phi
  Eigen::VectorXd integral_pass_;
  bool passed_ = false;
};

}  // namespace

std::unique_ptr<Solver> make_baumgarte(const scene_model::Model& model, const Settings& settings, bool second_order) {
  return std::make_unique<Baumgarte>(model, settings, second_order);
}

}  // namespace stagger::constraint
