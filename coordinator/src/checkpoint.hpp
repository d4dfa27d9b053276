// Internal: checkpoint.pb (--checkpoint-every, --resume): the coordinator's state, the two modules'
// states (Snapshot) and the summary's running figures, written atomically.
#pragma once

#include <cstdint>
#include <string>

#include <Eigen/Core>

#include "coordinator/run.hpp"
#include "stagger_proto/messages.pb.h"

namespace stagger::coordinator {

/// The running figures behind the summary's means (passes and projections over the steps so far)
/// and the energy's origin.
struct Totals {
  std::int64_t passes = 0;
  std::int64_t projections = 0;
  double energy0 = 0.0;
  Eigen::VectorXd rate_1, rate_2;  // B v + dPhi/dt of the last two committed steps (Run::check_velocity)
  int velocity_check_wait = 0;  // steps within bound the velocity check still waits for after an event (Run::check_velocity)
};

/// out_dir/checkpoint.pb for --resume. Error(bad_scene) with the reason when it is missing, empty,
/// damaged (checksum), written for another scene (digest) or with other settings (h, the solver's,
/// iteration, output stride), or when its step is not inside the run (1 .. steps - 1).
wire::Checkpoint read_checkpoint(const std::string& out_dir, std::uint64_t digest, const Settings& settings);

/// Stores the run's settings in the checkpoint, then its checksum (last: it covers everything).
void stamp_checkpoint(const Settings& settings, wire::Checkpoint& checkpoint);

/// The summary's running figures into and out of a checkpoint.
void put_totals(const Summary& summary, const Totals& totals, wire::RunTotals* out);
void get_totals(const wire::RunTotals& in, Summary& summary, Totals& totals);

/// Writes out_dir/checkpoint.pb.tmp, then renames it over checkpoint.pb. Error(io) if it cannot.
void write_checkpoint(const std::string& out_dir, const wire::Checkpoint& checkpoint);

}  // namespace stagger::coordinator
