#include "checkpoint.hpp"

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "output.hpp"
#include "scene_io/scene.hpp"
#include "stagger/solver_config.hpp"
#include "stagger/vectors.hpp"
#include "stagger_core/error.hpp"

namespace stagger::coordinator {

namespace {

std::uint64_t checksum_of(wire::Checkpoint c) {
  c.clear_checksum();
  return scene_model::message_digest(c);
}

std::string hex(std::uint64_t x) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(x));
  return buf;
}

// The shortest decimal that reads back as x.
std::string g17(double x) {
  char buf[32];
  for (int digits = 1; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof buf, "%.*g", digits, x);
    if (std::strtod(buf, nullptr) == x) break;
  }
  return buf;
}

// The first setting in which the checkpoint and the run differ, "" if none.
std::string settings_difference(const wire::Checkpoint& c, const Settings& run) {
  const core::SolverConfig was = wire::get(c.solver());
  auto differs = [](const std::string& what, const std::string& then, const std::string& now) {
    return what + " was " + then + ", the run's scene.pbtxt says " + now;
  };
  if (c.h() != run.h) return differs("h", g17(c.h()), g17(run.h));
  if (was.method != run.method) return differs("constraint_solver", "'" + was.method + "'", "'" + run.method + "'");
  const std::pair<const char*, std::pair<double, double>> numbers[] = {
      {"eps", {was.eps, run.eps}},   {"gamma", {was.gamma, run.gamma}}, {"alpha", {was.alpha, run.alpha}},
      {"beta", {was.beta, run.beta}}, {"tol", {was.tol, run.tol}}};
  for (const auto& [name, values] : numbers) {
    if (values.first != values.second) return differs(name, g17(values.first), g17(values.second));
  }
  if (was.max_passes != run.max_passes) return differs("max_passes", std::to_string(was.max_passes), std::to_string(run.max_passes));
  if (was.predictor != run.predictor) return differs("predictor", std::to_string(was.predictor), std::to_string(run.predictor));
  if (c.newton() != run.newton) return differs("iteration", c.newton() ? "newton" : "fixed-point", run.newton ? "newton" : "fixed-point");
  if (c.output_stride() != run.output_stride) {
    return differs("output_interval / h", std::to_string(c.output_stride()), std::to_string(run.output_stride));
  }
  return {};
}

}  // namespace

wire::Checkpoint read_checkpoint(const std::string& out_dir, std::uint64_t digest, const Settings& settings) {
  const std::string path = out_dir + "/checkpoint.pb";
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::bad_scene, path + ": missing or unreadable: nothing to resume");
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (bytes.empty()) throw Error(ErrorCode::bad_scene, path + ": empty (0 bytes): nothing to resume");
  wire::Checkpoint checkpoint;
  if (!checkpoint.ParseFromString(bytes)) {
    throw Error(ErrorCode::bad_scene, path + ": damaged (not a stagger.wire.Checkpoint): nothing to resume");
  }
  if (checkpoint.checksum() == 0) {
    throw Error(ErrorCode::bad_scene, path + ": has no checksum (written by an older Stagger?): nothing to resume");
  }
  if (const std::uint64_t sum = checksum_of(checkpoint); sum != checkpoint.checksum()) {
    throw Error(ErrorCode::bad_scene, path + ": damaged: its checksum is " + hex(checkpoint.checksum()) +
                                          ", its content sums to " + hex(sum));
  }
  if (checkpoint.scene_digest() != digest) {
    throw Error(ErrorCode::bad_scene, path + ": written for another scene (its digest " + hex(checkpoint.scene_digest()) +
                                          ", the run's scene.pbtxt " + hex(digest) + ")");
  }
  if (const std::string difference = settings_difference(checkpoint, settings); !difference.empty()) {
    throw Error(ErrorCode::bad_scene, path + ": written with other settings: " + difference);
  }
  if (checkpoint.step() < 1 || checkpoint.step() >= settings.steps) {
    throw Error(ErrorCode::bad_scene, path + ": its step " + std::to_string(checkpoint.step()) +
                                          " is not inside the run (1 to " + std::to_string(settings.steps - 1) +
                                          "; end_time / h = " + std::to_string(settings.steps) + " steps)");
  }
  if (!checkpoint.has_totals()) {
    throw Error(ErrorCode::bad_scene, path + ": Checkpoint.totals is missing (written by protocol 1?): nothing to resume");
  }
  return checkpoint;
}

void stamp_checkpoint(const Settings& settings, wire::Checkpoint& checkpoint) {
  checkpoint.set_h(settings.h);
  wire::put(static_cast<const core::SolverConfig&>(settings), checkpoint.mutable_solver());
  checkpoint.set_newton(settings.newton);
  checkpoint.set_output_stride(settings.output_stride);
  checkpoint.set_checksum(checksum_of(checkpoint));
}

void put_totals(const Summary& summary, const Totals& totals, wire::RunTotals* out) {
  out->set_passes(totals.passes);
  out->set_projection_iterations(totals.projections);
  out->set_passes_max(summary.passes_max);
  out->set_nonconverged_steps(summary.nonconverged_steps);
  out->set_max_constraint_violation(summary.max_constraint_violation);
  if (summary.max_energy_drift) out->set_max_energy_drift(*summary.max_energy_drift);
  if (summary.trajectory_error_max) out->set_trajectory_error_max(*summary.trajectory_error_max);
  if (summary.trajectory_error_end) out->set_trajectory_error_end(*summary.trajectory_error_end);
  out->set_max_cond_s(summary.max_cond_s);
  out->set_projection_iterations_max(summary.projection_iterations_max);
  out->set_energy0(totals.energy0);
  out->set_first_nonconverged_step(summary.first_nonconverged_step);
  if (summary.max_kinetic_energy) out->set_max_kinetic_energy(*summary.max_kinetic_energy);
  out->set_max_velocity_violation(summary.max_velocity_violation);
  out->set_velocity_scale(summary.velocity_scale);
  out->set_first_velocity_step(summary.first_velocity_step);
  out->set_first_velocity_t(summary.first_velocity_t);
  out->set_first_velocity_violation(summary.first_velocity_violation);
  out->set_velocity_check_wait(totals.velocity_check_wait);
  wire::put(totals.rate_1, out->mutable_rate_1());
  wire::put(totals.rate_2, out->mutable_rate_2());
}

void get_totals(const wire::RunTotals& in, Summary& summary, Totals& totals) {
  totals.passes = in.passes();
  totals.projections = in.projection_iterations();
  totals.energy0 = in.energy0();
  summary.passes_max = in.passes_max();
  summary.nonconverged_steps = in.nonconverged_steps();
  summary.first_nonconverged_step = in.first_nonconverged_step();
  summary.max_constraint_violation = in.max_constraint_violation();
  if (in.has_max_energy_drift()) summary.max_energy_drift = in.max_energy_drift();
  if (in.has_trajectory_error_max()) summary.trajectory_error_max = in.trajectory_error_max();
  if (in.has_trajectory_error_end()) summary.trajectory_error_end = in.trajectory_error_end();
  summary.max_cond_s = in.max_cond_s();
  summary.projection_iterations_max = in.projection_iterations_max();
  if (in.has_max_kinetic_energy()) summary.max_kinetic_energy = in.max_kinetic_energy();
  summary.max_velocity_violation = in.max_velocity_violation();
  summary.velocity_scale = in.velocity_scale();
  summary.first_velocity_step = in.first_velocity_step();
  summary.first_velocity_t = in.first_velocity_t();
  summary.first_velocity_violation = in.first_velocity_violation();
  totals.velocity_check_wait = in.velocity_check_wait();
  totals.rate_1 = Eigen::Map<const Eigen::VectorXd>(in.rate_1().data(), in.rate_1_size());
  totals.rate_2 = Eigen::Map<const Eigen::VectorXd>(in.rate_2().data(), in.rate_2_size());
}

void write_checkpoint(const std::string& out_dir, const wire::Checkpoint& checkpoint) {
  const std::string tmp = out_dir + "/checkpoint.pb.tmp";
  std::string bytes;
  if (!checkpoint.SerializeToString(&bytes)) throw Error(ErrorCode::io, tmp + ": cannot serialize the checkpoint");
  write_file(tmp, bytes);  // a full disk: removed, and the last checkpoint.pb stays as it was
  std::error_code ec;
  std::filesystem::rename(tmp, out_dir + "/checkpoint.pb", ec);
  if (ec) throw Error(ErrorCode::io, out_dir + "/checkpoint.pb: cannot replace the checkpoint: " + ec.message());
}

}  // namespace stagger::coordinator
