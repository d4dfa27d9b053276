#include "ida_peer/ida_ggl.hpp"

#include <chrono>
#include <cmath>
#include <memory>
#include <vector>

#include <ida/ida.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "scene_io/reference.hpp"
#include "stagger_core/model.hpp"

namespace stagger::ida_peer {

namespace {

struct Problem {
  const scene_model::Model* model;
  std::vector<int> holonomic;  // indices of the holonomic rows
  int n, m, mh;
};

Eigen::Map<const Eigen::VectorXd> view(N_Vector x, int offset, int size) {
  return {N_VGetArrayPointer(x) + offset, size};
}

// F(t, y, y') = 0 for y = (q, v, lambda, mu).
int residual(sunrealtype t, N_Vector yy, N_Vector yp, N_Vector rr, void* user) {
  const Problem& p = *static_cast<const Problem*>(user);
  const int n = p.n, m = p.m, mh = p.mh;
  const Eigen::VectorXd q = view(yy, 0, n), v = view(yy, n, n);
  const Eigen::VectorXd lambda = view(yy, 2 * n, m), mu = view(yy, 2 * n + m, mh);
  const auto qp = view(yp, 0, n), vp = view(yp, n, n);
  Eigen::Map<Eigen::VectorXd> r(N_VGetArrayPointer(rr), 2 * n + m + mh);
  const scene_model::Model& model = *p.model;
  const Eigen::VectorXd& Minv = model.inv_mass();
  const Eigen::MatrixXd B = model.B(q, t);
  const Eigen::MatrixXd Bh = B(p.holonomic, Eigen::all);
  r.segment(0, n) = qp - v + Minv.cwiseProduct(Bh.transpose() * mu);
  r.segment(n, n) = vp - Minv.cwiseProduct(model.Q(q, v, t) - B.transpose() * lambda);
  // Velocity level: B v + dPhi/dt for holonomic rows, Phi = A v for nonholonomic rows.
  r.segment(2 * n, m) = B * v + model.phi_t(q, t);
  r.segment(2 * n + m, mh) = model.phi(q, v, t)(p.holonomic);
  return r.allFinite() ? 0 : 1;  // a recoverable error: IDA cuts the step
}

}  // namespace

Result run_ida_ggl(const scene_model::LoadedScene& scene, double rtol, std::optional<double> end_time,
                   const std::string& reference) {
  Result result;
  if (scene.scene.events_size() > 0) {
    result.status = "refused: the IDA peer does not handle events";
    return result;
  }
  const scene_model::Model model(scene.description());
  Problem p{&model, {}, model.n(), model.m(), 0};
  for (int i = 0; i < p.m; ++i) {
    if (!model.nonholonomic_rows()[static_cast<std::size_t>(i)]) p.holonomic.push_back(i);
  }
  p.mh = static_cast<int>(p.holonomic.size());
  const int n = p.n, m = p.m, mh = p.mh, N = 2 * n + m + mh;
  const double T = end_time ? *end_time : scene.scene.solver().end_time();
  std::optional<scene_model::Reference> ref;
  if (!reference.empty()) ref.emplace(reference, model.coordinate_names());

  SUNContext ctx = nullptr;
  SUNContext_Create(nullptr, &ctx);
  N_Vector yy = N_VNew_Serial(N, ctx), yp = N_VNew_Serial(N, ctx), id = N_VNew_Serial(N, ctx);
  const Eigen::VectorXd q0 = model.initial_q(), v0 = model.initial_v();
  const scene_model::InitialState init = scene_model::consistent_initial_state(model, q0, v0, 0.0);
  Eigen::Map<Eigen::VectorXd> y(N_VGetArrayPointer(yy), N), yd(N_VGetArrayPointer(yp), N), ids(N_VGetArrayPointer(id), N);
  y.setZero();
  yd.setZero();
  y << q0, v0, init.lambda, Eigen::VectorXd::Zero(mh);
  yd.head(2 * n) << v0, init.a;
  ids.setZero();
  ids.head(2 * n).setOnes();

  const auto start = std::chrono::steady_clock::now();
  void* mem = IDACreate(ctx);
  SUNMatrix A = SUNDenseMatrix(N, N, ctx);
  SUNLinearSolver LS = SUNLinSol_Dense(yy, A, ctx);
  IDAInit(mem, residual, 0.0, yy, yp);
  IDASStolerances(mem, rtol, rtol);
  IDASetUserData(mem, &p);
  IDASetLinearSolver(mem, LS, A);
  IDASetId(mem, id);
  IDASetSuppressAlg(mem, SUNTRUE);
  IDASetMaxNumSteps(mem, 1000000);
  IDASetMaxConvFails(mem, 100);
  IDASetInitStep(mem, 1e-4 * std::sqrt(rtol));

  const double E0 = model.conservative() ? model.kinetic_energy(v0) + model.potential_energy(q0, 0.0) : 0.0;
  if (model.conservative()) result.max_energy_drift = 0.0;
  const auto outputs = static_cast<long>(std::llround(T / 0.01));
  for (long k = 1; k <= outputs; ++k) {
    const double tout = 0.01 * static_cast<double>(k);
    sunrealtype tret = 0;
    const int flag = IDASolve(mem, tout, &tret, yy, yp, IDA_NORMAL);
    if (flag < 0) {
      result.status = "IDASolve failed with flag " + std::to_string(flag) + " at t = " + std::to_string(tret);
      break;
    }
    const Eigen::VectorXd q = y.head(n), v = y.segment(n, n);
    if (m) result.max_constraint_violation = std::max(result.max_constraint_violation, model.phi(q, v, tout).cwiseAbs().maxCoeff());
    if (result.max_energy_drift) {
      const double E = model.kinetic_energy(v) + model.potential_energy(q, tout);
      result.max_energy_drift = std::max(*result.max_energy_drift, std::abs(E - E0));
    }
    if (ref) {
      const double err = ref->error(tout, q);
      if (err >= 0) {
        result.trajectory_error_max = std::max(result.trajectory_error_max.value_or(0.0), err);
        result.trajectory_error_end = err;
      }
    }
  }
  result.wall_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  long steps = 0, iterations = 0;
  IDAGetNumSteps(mem, &steps);
  IDAGetNumNonlinSolvIters(mem, &iterations);
  result.steps = steps;
  result.newton_iterations_per_step = steps ? static_cast<double>(iterations) / static_cast<double>(steps) : 0.0;
  IDAFree(&mem);
  SUNLinSolFree(LS);
  SUNMatDestroy(A);
  N_VDestroy(yy);
  N_VDestroy(yp);
  N_VDestroy(id);
  SUNContext_Free(&ctx);
  return result;
}

}  // namespace stagger::ida_peer
