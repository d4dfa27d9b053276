// The staggered lambda equation, Park and Chiou (1988) Eqs. (26)-(31), discretized by the
// trapezoid (METHOD.md section 1; delta = h/2; S = B M^-1 B^T, B and Phi at the pass point qh):
//   holonomic, literal (Eq. 31):
//     (eps I + delta^2 S) lambda = eps hl + delta B w + delta dPhi/dt,   hl = lambda^n + delta lambda_d^n
//   holonomic, position-consistent (eps Delta lambda = Delta Phi, Phi linearized at qh):
//     (eps I + delta^2 S) lambda = eps lambda^n - Phi^n + Phi(qh) + B (hq + delta w - qh)
//   nonholonomic (Eq. 26), every variant, row scaled by delta to keep the matrix symmetric:
//     (delta eps I + delta^2 S) lambda = delta eps hl + delta^2 (B a_free + g)
// The iteration matrix D + delta^2 S is factored by Cholesky (never S^-1); lambda_d = (lambda - hl)/delta.
// staggered-projected (METHOD.md section 5): the literal step, then at commit Newton projections
// of q onto Phi = 0 and of v onto B v + dPhi/dt = 0 through (eps_p I + S). A displacement d (n) moves q by
// Model::integrate (q + d in a planar scene) and B is the velocity Jacobian (dPhi/dq on planar coordinates).
#include <cmath>

#include <Eigen/SparseCholesky>

#include "linalg.hpp"
#include "solvers.hpp"
#include "stagger_core/error.hpp"

namespace stagger::constraint {

namespace {

enum class Variant { literal, position, projected };

class Staggered final : public Solver {
 public:
  Staggered(const scene_model::Model& model, const Settings& s, Variant variant)
      : model_(model), eps_(s.eps), delta_(0.5 * s.h), t0_(s.t0), variant_(variant) {}

  // B w always; hq for the position-consistent right-hand side; a_free for nonholonomic rows.
  PointNeeds needs() const override { return {true, variant_ == Variant::position, model_.has_nonholonomic()}; }

  void init(const Eigen::VectorXd& q, const Eigen::VectorXd& v, const Eigen::VectorXd& lambda) override {
    require_size("Staggered::init", "lambda", lambda.size(), model_.m());
    lambda_ = lambda;
    lambda_d_ = Eigen::VectorXd::Zero(model_.m());  // consistent: eps lambda_d = B v = 0
    phi_ = model_.phi(q, v, t0_);
  }

  PassOutput pass(const PassInput& in) override {
    const int m = model_.m();
    const auto& nh = model_.nonholonomic_rows();
    const bool sparse = m > scene_model::kDenseMaxRows;
    // B at the pass point, dense for small scenes, sparse (and S banded for a chain) for large ones.
    // Workspaces are members: their storage is reused from pass to pass.
    Eigen::MatrixXd& B = B_;
    Eigen::MatrixXd& S = S_;
    const Eigen::SparseMatrix<double>& Bs = sparse ? model_.B_sparse(in.q, in.t, jacobian_) : empty_;
    if (!sparse) {
      B = model_.B(in.q, in.t);
      S = scene_model::schur(model_, B);
    }
    auto times_B = [&](const Eigen::VectorXd& x) -> Eigen::VectorXd { return sparse ? Eigen::VectorXd(Bs * x) : Eigen::VectorXd(B * x); };
    hl_ = lambda_ + delta_ * lambda_d_;
    const Eigen::VectorXd& hl = hl_;
    Eigen::VectorXd& rhs = rhs_;
    Eigen::VectorXd& diag = diag_;
    rhs.resize(m);
    diag.resize(m);
    Eigen::VectorXd& Bw = Bw_;
    if (sparse) Bw = Bs * in.w;
    else Bw.noalias() = B * in.w;
    const bool position = variant_ == Variant::position;
    Eigen::VectorXd phi_h, free_shift, g, phi_t, Ba;
    if (position) {
      phi_h = model_.phi(in.q, in.v, in.t);
      // B (hq (+) delta w - qh): the free displacement from the pass point, on the configuration space.
      model_.integrate(in.hq, delta_ * in.w, q_free_);
      free_shift = times_B(model_.difference(q_free_, in.q));
    } else {
      phi_t = model_.phi_t(in.q, in.t);
    }
    if (model_.has_nonholonomic()) {
      g = model_.g(in.q, in.v, in.t);
      Ba = times_B(in.a_free);
    }
    for (int i = 0; i < m; ++i) {
      if (nh[i]) {
        diag[i] = delta_ * eps_;
        rhs[i] = delta_ * eps_ * hl[i] + delta_ * delta_ * (Ba[i] + g[i]);
      } else if (position) {
        diag[i] = eps_;
        rhs[i] = eps_ * lambda_[i] - phi_[i] + phi_h[i] + free_shift[i];
      } else {
        diag[i] = eps_;
        rhs[i] = eps_ * hl[i] + delta_ * (Bw[i] + phi_t[i]);
      }
    }
    PassOutput out;
    if (sparse) {
      // delta^2 S + diag in S's kept pattern; the symbolic factorization is kept while the pattern is (it
      // changes only with the rows).
      const Eigen::SparseMatrix<double>& As = schur_.compute(Bs, model_.inv_mass(), delta_ * delta_, diag);
      if (!llt_ready_ || schur_.rebuilt()) {
        sparse_llt_.analyzePattern(As);
        llt_ready_ = true;
      }
      sparse_llt_.factorize(As);
      if (sparse_llt_.info() != Eigen::Success) {
        throw Error(ErrorCode::solver_failed, "constraint module: sparse Cholesky of eps*I + delta^2*S failed (not positive "
                                              "definite): dependent constraint rows need eps > 0", in.step, in.t);
      }
      out.lambda = sparse_llt_.solve(rhs);
      require_finite(out.lambda, model_.row_names(), in.step, in.t);
      out.f = Bs.transpose() * out.lambda;
    } else {
      Eigen::MatrixXd& A = A_;
      A = (delta_ * delta_) * S;
      A.diagonal() += diag;
      llt_.compute(A);
      if (llt_.info() != Eigen::Success) (void)factor_or_throw(A, "eps*I + delta^2*S", model_.row_names(), in.step, in.t);
      out.lambda = llt_.solve(rhs);
      require_finite(out.lambda, model_.row_names(), in.step, in.t);
      out.f = B.transpose() * out.lambda;
      out.cond_s = condition_estimate(S);
    }
    lambda_pass_ = out.lambda;
    have_pass_ = true;
    return out;
  }

  CommitOutput commit(std::int64_t step, double t, const Eigen::VectorXd& q, const Eigen::VectorXd& v) override {
    if (!have_pass_ || lambda_pass_.size() != model_.m()) {
      throw Error(ErrorCode::bad_message, "ConCommit without a pass in this step", step, t);
    }
    lambda_d_ = (lambda_pass_ - hl_) / delta_;
    lambda_ = lambda_pass_;
    CommitOutput out;
    if (variant_ == Variant::projected) {
      out = project(step, t, q, v);
      model_.integrate(q, out.dq, q_free_);
      phi_ = model_.phi(q_free_, v + out.dv, t);
    } else {
      phi_ = model_.phi(q, v, t);
    }
    have_pass_ = false;
    return out;
  }

  void remap(const std::vector<int>& old_of_new, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
             double t) override {
    lambda_ = remap_rows(lambda_, old_of_new);
    lambda_d_ = remap_rows(lambda_d_, old_of_new);
    phi_ = model_.phi(q, v, t);
  }

  void restart(const Eigen::VectorXd& lambda, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) override {
    lambda_ = lambda;
    lambda_d_.setZero(lambda.size());
    phi_ = model_.phi(q, v, t);
  }

  std::vector<double> save() const override {
    std::vector<double> out;
    pack(out, lambda_);
    pack(out, lambda_d_);
    pack(out, phi_);
    return out;
  }
  void restore(const std::vector<double>& state) override {
    std::size_t at = 0;
    lambda_ = unpack(state, at);
    lambda_d_ = unpack(state, at);
    phi_ = unpack(state, at);
  }

 private:
  // METHOD.md section 5, steps 3-4: up to 3 Newton projections of q onto the holonomic rows, a fresh
  // S and factor each (reusing the lambda solve's factor stalls at 1e-7), then v onto all rows.
  CommitOutput project(std::int64_t step, double t, const Eigen::VectorXd& q0, const Eigen::VectorXd& v0) {
    constexpr double kTolP = 1e-12;
    constexpr int kMaxIterations = 3;
    const auto& nh = model_.nonholonomic_rows();
    const Eigen::VectorXd& Minv = model_.inv_mass();
    std::vector<int> holo;
    for (int i = 0; i < model_.m(); ++i) {
      if (!nh[i]) holo.push_back(i);
    }
    auto regularized = [&](const Eigen::MatrixXd& Bk) {
      Eigen::MatrixXd S = Bk * Minv.asDiagonal() * Bk.transpose();
      const double eps_p = std::max(eps_, 1e-8 * (S.size() ? S.diagonal().maxCoeff() : 0.0));
      S.diagonal().array() += eps_p;
      return S;
    };
    if (model_.m() > scene_model::kDenseMaxRows) return project_sparse(step, t, q0, v0, holo);
    Eigen::VectorXd q = q0, v = v0;
    CommitOutput out;
    std::vector<std::string> holo_names;
    for (int i : holo) holo_names.push_back(model_.row_names()[static_cast<std::size_t>(i)]);
    for (int j = 0; j < kMaxIterations && !holo.empty(); ++j) {
      const Eigen::VectorXd P = model_.phi(q, v, t)(holo);
      if (P.lpNorm<Eigen::Infinity>() <= kTolP) break;
      const Eigen::MatrixXd Bk = model_.B(q, t)(holo, Eigen::all);
      const Eigen::VectorXd mu =
          factor_or_throw(regularized(Bk), "eps_p*I + S (position projection)", holo_names, step, t).solve(P);
      model_.integrate(q, -Minv.cwiseProduct(Bk.transpose() * mu), q);
      ++out.projection_iterations;
    }
    const Eigen::MatrixXd B = model_.B(q, t);
    Eigen::VectorXd rate = B * v + model_.phi_t(q, t);
    const Eigen::VectorXd nu =
        factor_or_throw(regularized(B), "eps_p*I + S (velocity projection)", model_.row_names(), step, t).solve(rate);
    v -= Minv.cwiseProduct(B.transpose() * nu);
    out.dq = model_.difference(q, q0);
    out.dv = v - v0;
    out.f = B.transpose() * lambda_;
    return out;
  }

  // The same projections for a large scene (m > kDenseMaxRows): B sparse, eps_p I + S assembled in its kept
  // pattern and factored by sparse Cholesky, the ordering kept while the pattern is.
  CommitOutput project_sparse(std::int64_t step, double t, const Eigen::VectorXd& q0, const Eigen::VectorXd& v0,
                              const std::vector<int>& holo) {
    constexpr double kTolP = 1e-12;
    constexpr int kMaxIterations = 3;
    const Eigen::VectorXd& Minv = model_.inv_mass();
    const int m = model_.m();
    // The holonomic rows of B: B itself when every row is (no copy), else a selection.
    Eigen::SparseMatrix<double> select(static_cast<Eigen::Index>(holo.size()), m), selected;
    const bool all_rows = static_cast<int>(holo.size()) == m;
    if (!all_rows) {
      std::vector<Eigen::Triplet<double>> ones;
      for (std::size_t r = 0; r < holo.size(); ++r) ones.emplace_back(static_cast<int>(r), holo[r], 1.0);
      select.setFromTriplets(ones.begin(), ones.end());
    }
    auto solve = [&](const Eigen::SparseMatrix<double>& Bk, const Eigen::VectorXd& rhs, const char* what) {
      const Eigen::VectorXd s_diag = Bk.cwiseAbs2() * Minv;  // diag(S)
      const double eps_p = std::max(eps_, 1e-8 * (s_diag.size() ? s_diag.maxCoeff() : 0.0));
      const Eigen::SparseMatrix<double>& A =
          projection_schur_.compute(Bk, Minv, 1.0, Eigen::VectorXd::Constant(Bk.rows(), eps_p));
      if (!projection_ready_ || projection_schur_.rebuilt()) {
        projection_llt_.analyzePattern(A);
        projection_ready_ = true;
      }
      projection_llt_.factorize(A);
      if (projection_llt_.info() != Eigen::Success) {
        throw Error(ErrorCode::solver_failed, std::string("constraint module: sparse Cholesky of ") + what +
                                                  " failed (not positive definite)", step, t);
      }
      Eigen::VectorXd x = projection_llt_.solve(rhs);
      require_finite(x, model_.row_names(), step, t);
      return x;
    };
    Eigen::VectorXd q = q0, v = v0;
    CommitOutput out;
    for (int j = 0; j < kMaxIterations && !holo.empty(); ++j) {
      const Eigen::VectorXd phi = model_.phi(q, v, t);
      const Eigen::VectorXd P = all_rows ? phi : Eigen::VectorXd(phi(holo));
      if (P.lpNorm<Eigen::Infinity>() <= kTolP) break;
      const Eigen::SparseMatrix<double>& B = model_.B_sparse(q, t, projection_jacobian_);
      if (!all_rows) selected = select * B;
      const Eigen::SparseMatrix<double>& Bk = all_rows ? B : selected;
      const Eigen::VectorXd mu = solve(Bk, P, "eps_p*I + S (position projection)");
      model_.integrate(q, -Minv.cwiseProduct(Bk.transpose() * mu), q);
      ++out.projection_iterations;
    }
    const Eigen::SparseMatrix<double>& B = model_.B_sparse(q, t, projection_jacobian_);
    const Eigen::VectorXd rate = B * v + model_.phi_t(q, t);
    const Eigen::VectorXd nu = solve(B, rate, "eps_p*I + S (velocity projection)");
    v -= Minv.cwiseProduct(B.transpose() * nu);
    out.dq = model_.difference(q, q0);
    out.dv = v - v0;
    out.f = B.transpose() * lambda_;
    return out;
  }

  const scene_model::Model& model_;
  double eps_, delta_, t0_;

 public:
  void set_step(double h) override { delta_ = 0.5 * h; }

 private:
  Variant variant_;
  Eigen::VectorXd lambda_, lambda_d_, phi_;  // committed at step n
  Eigen::VectorXd hl_, lambda_pass_;         // of the step in progress
  bool have_pass_ = false;
  Eigen::MatrixXd B_, S_, A_;                // pass workspaces (dense)
  Eigen::VectorXd rhs_, diag_, Bw_;
  Eigen::VectorXd q_free_;                   // a configuration (nq): hq (+) delta w, q (+) dq
  Eigen::LLT<Eigen::MatrixXd> llt_;
  // Large scenes: B and delta^2 S + diag in their kept patterns, the sparse factor, its symbolic part reused
  // while the pattern is unchanged.
  scene_model::Model::SparseWorkspace jacobian_;
  SchurAssembly schur_;
  const Eigen::SparseMatrix<double> empty_;
  Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> sparse_llt_;
  bool llt_ready_ = false;
  // staggered-projected in a large scene: the projections' B, eps_p I + S and factor (project_sparse).
  scene_model::Model::SparseWorkspace projection_jacobian_;
  SchurAssembly projection_schur_;
  Eigen::SimplicialLLT<Eigen::SparseMatrix<double>> projection_llt_;
  bool projection_ready_ = false;
};

}  // namespace

std::unique_ptr<Solver> make_staggered(const scene_model::Model& model, const Settings& settings,
                                       const std::string& variant) {
  const Variant v = variant == "position" ? Variant::position
                    : variant == "projected" ? Variant::projected
                                             : Variant::literal;
  return std::make_unique<Staggered>(model, settings, v);
}

}  // namespace stagger::constraint
