#include "checkpoint.hpp"

#include <filesystem>
#include <fstream>

#include "output.hpp"
#include "stagger_core/error.hpp"

namespace stagger::coordinator {

wire::Checkpoint read_checkpoint(const std::string& out_dir, std::uint64_t digest) {
  const std::string path = out_dir + "/checkpoint.pb";
  std::ifstream in(path, std::ios::binary);
  wire::Checkpoint checkpoint;
  if (!in || !checkpoint.ParseFromIstream(&in)) {
    throw Error(ErrorCode::bad_scene, path + ": missing or unreadable: nothing to resume");
  }
  if (checkpoint.scene_digest() != digest) {
    throw Error(ErrorCode::bad_scene, path + ": written for another scene (digest differs)");
  }
  if (!checkpoint.has_totals()) {
    throw Error(ErrorCode::bad_scene, path + ": Checkpoint.totals is missing (written by protocol 1?): nothing to resume");
  }
  return checkpoint;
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
}

void get_totals(const wire::RunTotals& in, Summary& summary, Totals& totals) {
  totals.passes = in.passes();
  totals.projections = in.projection_iterations();
  totals.energy0 = in.energy0();
  summary.passes_max = in.passes_max();
  summary.nonconverged_steps = in.nonconverged_steps();
  summary.max_constraint_violation = in.max_constraint_violation();
  if (in.has_max_energy_drift()) summary.max_energy_drift = in.max_energy_drift();
  if (in.has_trajectory_error_max()) summary.trajectory_error_max = in.trajectory_error_max();
  if (in.has_trajectory_error_end()) summary.trajectory_error_end = in.trajectory_error_end();
  summary.max_cond_s = in.max_cond_s();
  summary.projection_iterations_max = in.projection_iterations_max();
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
