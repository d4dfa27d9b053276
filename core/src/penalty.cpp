// Penalty methods through the staggered modules (METHOD.md section 1):
//   penalty (Eq. 23): lambda = Phi(qh)/eps, no lambda equation. Diverges for eps below about
//     delta^2 |S| when staggered (METHOD.md T19); the run then stops on a non-finite value or
//     a growing violation.
//   augmented-lagrangian: lambda_k = lambda_{k-1} + Phi(qh_k)/eps per pass, starting from
//     lambda^n; converged, Phi -> 0 and lambda is the Lagrange multiplier.
#include <cmath>

#include "linalg.hpp"
#include "solvers.hpp"
#include "stagger_core/error.hpp"

namespace stagger::constraint {

namespace {

class Penalty final : public Solver {
 public:
  Penalty(const scene_model::Model& model, const Settings& s, bool augmented)
      : model_(model), eps_(s.eps), augmented_(augmented) {}

  void init(const Eigen::VectorXd&, const Eigen::VectorXd&, const Eigen::VectorXd& lambda) override {
    require_size("Penalty::init", "lambda", lambda.size(), model_.m());
    lambda_ = lambda;
    lambda_pass_ = lambda;
  }

  PointNeeds needs() const override { return {false, false, false}; }  // Phi and B at (q, v) only

  PassOutput pass(const PassInput& in) override {
    const Eigen::MatrixXd B = model_.B(in.q, in.t);
    const Eigen::VectorXd phi_h = model_.phi(in.q, in.v, in.t);
    PassOutput out;
    if (augmented_) {
      if (!in_step_) lambda_pass_ = lambda_;
      out.lambda = lambda_pass_ + phi_h / eps_;
    } else {
      out.lambda = phi_h / eps_;
    }
    in_step_ = true;
    require_finite(out.lambda, model_.row_names(), in.step, in.t);
    out.f = B.transpose() * out.lambda;
    if (model_.m() <= kConditionMaxRows) out.cond_s = condition_estimate(scene_model::schur(model_, B));
    lambda_pass_ = out.lambda;
    return out;
  }

  CommitOutput commit(std::int64_t step, double t, const Eigen::VectorXd&, const Eigen::VectorXd&) override {
    if (!in_step_) throw Error(ErrorCode::bad_message, "ConCommit without a pass in this step", step, t);
    lambda_ = lambda_pass_;
    in_step_ = false;
    return {};
  }

  void remap(const std::vector<int>& old_of_new, const Eigen::VectorXd&, const Eigen::VectorXd&, double) override {
    lambda_ = remap_rows(lambda_, old_of_new);
    lambda_pass_ = lambda_;
  }

  std::vector<double> save() const override {
    std::vector<double> out;
    pack(out, lambda_);
    return out;
  }
  void restore(const std::vector<double>& state) override {
    std::size_t at = 0;
    lambda_ = unpack(state, at);
    lambda_pass_ = lambda_;
  }

 private:
  const scene_model::Model& model_;
  double eps_;
  bool augmented_;
  bool in_step_ = false;
  Eigen::VectorXd lambda_, lambda_pass_;
};

}  // namespace

std::unique_ptr<Solver> make_penalty(const scene_model::Model& model, const Settings& settings, bool augmented) {
  return std::make_unique<Penalty>(model, settings, augmented);
}

}  // namespace stagger::constraint
