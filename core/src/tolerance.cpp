#include "stagger_core/tolerance.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCholesky>

namespace stagger::core {

namespace {

std::string fmt(double x) {
  std::ostringstream s;
  s.precision(3);
  s << x;
  return s.str();
}

struct Spectrum {
  double lo = 0.0, hi = 0.0;  // the smallest and largest eigenvalue of S (or pivot of its LDL^T)
};

Spectrum spectrum_of_s(const scene_model::Model& model, const Eigen::VectorXd& q, double t) {
  Spectrum out;
  if (model.m() <= scene_model::kDenseMaxRows) {
    const Eigen::MatrixXd S = scene_model::schur(model, model.B(q, t));
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(S, Eigen::EigenvaluesOnly);
    out.lo = eig.eigenvalues()[0];
    out.hi = eig.eigenvalues()[S.rows() - 1];
    return out;
  }
  const Eigen::SparseMatrix<double> B = model.B_sparse(q, t);
  const Eigen::SparseMatrix<double> S = B * model.inv_mass().asDiagonal() * B.transpose();
  const Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(S);
  if (ldlt.info() != Eigen::Success) return out;  // lo = 0: singular
  const Eigen::VectorXd d = ldlt.vectorD();
  out.lo = d.minCoeff();
  out.hi = d.maxCoeff();
  return out;
}

}  // namespace

ToleranceChoice choose_for_tolerance(const scene_model::Model& model, const Eigen::VectorXd& q0, double t0,
                                     double rtol, double atol, double h0) {
  ToleranceChoice c;
  c.max_passes = 30;
  c.tol = std::max(1e-3 * std::min(rtol, atol > 0.0 ? atol : rtol), 1e-13);
  c.tol_reason = "1e-3 min(rtol, atol), at least 1e-13";
  if (model.m() == 0) {
    c.eps_reason = "no constraint rows";
    return c;
  }
  // S with the rows active now, and with every row of the scene (those an event may add): dependent
  // rows after a lock need eps > 0 as much as dependent rows at the start.
  Spectrum s = spectrum_of_s(model, q0, t0);
  scene_model::ActiveSet every = model.active();
  std::fill(every.constraints.begin(), every.constraints.end(), true);
  const bool more_rows = !(every == model.active());
  if (more_rows) {
    scene_model::Model all = model;
    all.set_active(every);
    const Spectrum s_all = spectrum_of_s(all, q0, t0);
    if (!(s_all.lo * s.hi > s.lo * s_all.hi)) s = s_all;  // the worse of the two conditions
  }
  c.cond_s0 = s.lo > 0.0 ? s.hi / s.lo : std::numeric_limits<double>::infinity();
  const std::string which = more_rows ? "S (with every row an event may add)" : "S";
  const std::string state = c.cond_s0 <= kRegularConditionMax ? " is regular at t0 (cond " + fmt(c.cond_s0) + ")"
                                                              : " is singular at t0 (cond " + fmt(c.cond_s0) + ")";
  // Not 0 even where S is regular at t0: a singular position later (fourbar:1 at t = 3.14 s) then
  // stalls the steps at eps = 0 and at eps 1e-14, where this choice (7.5e-13 at rtol 1e-6) runs it.
  const double delta0 = 0.5 * h0;
  c.eps = rtol * delta0 * delta0 * std::max(s.hi, 0.0);
  c.eps_reason = which + state + ": rtol (h0/2)^2 sigma_max(S) = " + fmt(c.eps);
  return c;
}

}  // namespace stagger::core
