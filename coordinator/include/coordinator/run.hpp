// The coordinator: launches (or connects to) the two modules, staggers each step and writes
// the results (METHOD.md section 1, steps 0-6).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include <zmq.hpp>

#include "scene_io/scene.hpp"
#include "stagger_core/solver_config.hpp"
#include "stagger/channel.hpp"
#include "stagger_proto/messages.pb.h"

namespace stagger::coordinator {

/// Command-line values that override the scene's solver settings.
struct Overrides {
  std::optional<std::string> method;
  std::optional<double> eps, h, end_time, tol, output_interval, gamma, alpha, beta, rtol, atol;
  std::optional<int> max_passes, predictor;
  std::optional<std::string> iteration;  // fixed-point | newton
};

/// The settings of a run after the scene's values, the overrides and the defaults.
/// The solver's part (method, eps, gains, tol, max_passes, predictor) is core::SolverConfig, with
/// its defaults; the rest is the run's.
struct Settings : core::SolverConfig {
  double h = 0.01;
  double end_time = 1.0;
  bool newton = false;              // iteration: fixed-point (default) or newton
  bool pass_link = false;           // the constraint module drives the passes (one round trip each)
  std::int64_t steps = 0;           // end_time / h
  std::int64_t output_stride = 1;   // output_interval / h
  double initial_tolerance = 1e-8;
  double max_violation = 1.0;                      // diverged past this max |Phi|
  double rtol = 0.0, atol = 0.0;    // rtol > 0: error-controlled steps from h (docs/method.md 5.10)
  double output_interval = 0.0;     // rows at its multiples (error-controlled steps: by interpolation)
  // Given by a flag, or by a scene whose solver block sets rtol itself; with rtol, the others are
  // chosen from the tolerance (core::choose_for_tolerance, docs/method.md 5.11).
  bool eps_given = false, tol_given = false, max_passes_given = false;
};

/// Resolves and validates; throws stagger::Error(bad_scene) naming the field (or the flag).
Settings resolve_settings(const scene_model::LoadedScene& scene, const Overrides& overrides);
struct RunOptions;
/// The pass link is used for fixed-point runs over ipc, tcp and inproc, and with modules the
/// coordinator connects to, unless RunOptions::pass_link is off or the run is recorded.
bool use_pass_link(const RunOptions& options, const Settings& settings);

/// A module run as a thread of the coordinator (transport inproc): the module's run_server.
using InprocServer = wire::ServerFn;

/// A module's request handler made from a scene file (transport direct): the module's make_handler.
using DirectHandler = std::function<wire::InPlaceHandler(const std::string& scene_path)>;

struct RunOptions {
  scene_model::LoadedScene scene;
  Overrides overrides;
  std::string transport = "ipc";     // ipc | tcp | inproc | direct
  std::string out_dir;               // default results/<scene>-<method>
  std::string dynamics_exe;          // default: dynamics_module beside the coordinator
  std::string constraint_exe;        // default: constraint_module beside the coordinator
  std::string module_dir;            // where the built-in module executables are (default: beside this program)
  std::string dynamics_endpoint;     // connect to a running dynamics module instead
  std::string constraint_endpoint;   // connect to a running constraint module instead
  // CURVE with modules the coordinator connects to (required off loopback): key files.
  std::string curve_key;              // this coordinator's key pair (stagger_keygen NAME -> NAME.key)
  std::string dynamics_public_key;    // the dynamics module's public key (its NAME.pub)
  std::string constraint_public_key;  // the constraint module's public key
  std::chrono::milliseconds timeout{10000};  // every receive
  std::string reference;             // reference trajectory CSV (columns t and q names)
  std::string trace;                 // write one CSV line per exchanged message (debugging)
  bool record = false;               // write every exchange to out_dir/messages.rec (pass link off)
  bool plot = true;
  bool pass_link = true;  // ipc, tcp, inproc with fixed point: the modules exchange each pass directly
  std::int64_t checkpoint_every = 0;  // write out_dir/checkpoint.pb every N steps (0: never)
  bool resume = false;                // continue the run in out_dir from its checkpoint.pb
  // A step whose passes did not converge: "warn" finishes the run with status ok_with_warnings (exit 3),
  // "fail" stops it at that step (solver_failed, exit 1). Never "ok".
  std::string on_nonconverged = "warn";
  bool progress = true;              // on stderr, when it is a terminal and the run is long
  // Subsystems (docs/scaling.md): 0 the scene's own (its bodies' `subsystem` fields), 1 none (one
  // dynamics module), K > 1 a scene without them split into K groups of consecutive bodies.
  int subsystems = 0;
  int extrapolate = 0;               // Richardson over this many runs (h, h/2, ...; 0: off; run_extrapolated)
  InprocServer inproc_dynamics, inproc_constraint;
  DirectHandler direct_dynamics, direct_constraint;
};

/// The run's output folder: RunOptions::out_dir, or results/<scene>-<method> (with -extrapolated for
/// RunOptions::extrapolate), the names cut to letters, digits, '-' and '_'.
std::string output_dir(const RunOptions& options, const Settings& settings);
/// The folder of the extrapolation's run j (0: at h, 1: at h/2, ...): out_dir/h, out_dir/h2, ...
std::string extrapolation_run_dir(const std::string& out_dir, int j);
/// Refuses (stagger::Error(bad_scene), naming both paths) a RunOptions::trace that is one of the run's
/// outputs (trajectory.csv, summary.json, scene.pbtxt, checkpoint.pb, messages.rec, ...; those of the
/// extrapolation's runs too), the scene file or the reference: canonical paths are compared.
void check_trace(const RunOptions& options);

struct Summary {
  std::string scene, method, transport, status = "ok", out_dir;
  std::string extrapolation;  // "", "richardson-L" (L runs, h to h/2^(L-1); steps, messages, times summed), or
                              // "local-L" (--rtol with --extrapolate L: each step in 1, ..., L substeps, combined)
  double h = 0, end_time = 0, eps = 0, tol = 0;
  int max_passes = 0, predictor = 1;
  std::string iteration = "fixed-point";
  bool pass_link = false;  // the modules exchanged each pass directly
  std::int64_t steps = 0;           // committed steps
  int n = 0, m = 0;  // velocities, active rows at the start
  int nq = 0;        // coordinates (n but for the quaternions of a spatial scene)
  double passes_mean = 0;
  int passes_max = 0;
  std::int64_t nonconverged_steps = 0;
  std::int64_t first_nonconverged_step = 0;  // 0: none
  std::int64_t rejected_steps = 0;           // rolled back and run again
  double rtol = 0, atol = 0;                 // error control (0: fixed steps)
  double h_min_used = 0, h_max_used = 0;     // the smallest and largest accepted step
  std::int64_t min_h_steps = 0;              // accepted at the minimum h with the error above the tolerance
  std::string eps_choice, tol_choice;        // with rtol: where eps and tol came from, in words
  std::int64_t nonconverged_retakes = 0;     // with rtol: steps retaken smaller because their passes did not converge
  std::int64_t event_retakes = 0;            // with rtol: steps retaken shorter to end at an event's crossing
  double cond_s0 = 0;                        // with rtol: the estimate of cond(S) at t0 (the eps choice)
  std::optional<int> constraint_rank;        // rank of B at t0 (of m rows; dependent rows: below m); unset above 64 rows
  double projection_iterations_mean = 0;     // staggered-projected: Newton projections of q per step
  int projection_iterations_max = 0;
  double max_constraint_violation = 0;       // max over steps and rows of |Phi|
  double max_cond_s = 0;                     // max estimate of cond(S) over passes (0: not computed)
  std::optional<double> max_energy_drift;    // max |E - E0|, conservative scenes only
  std::optional<double> max_kinetic_energy;  // max 1/2 v^T M v, conservative scenes only (the drift's scale)
  // The velocity-level check (docs/method.md 5.13): max |B v + dPhi/dt| of the holonomic rows over the
  // committed steps it judged (not those right after an event that added rows, until they settle), the
  // velocity scale max |v| it is judged against, and the first step where it exceeded
  // kVelocityWarnFraction of that scale, alternating from step to step (0: none).
  double max_velocity_violation = 0;
  double velocity_scale = 0;
  std::int64_t first_velocity_step = 0;
  double first_velocity_t = 0, first_velocity_violation = 0;
  std::optional<double> trajectory_error_max, trajectory_error_end;  // against the reference, q only
  double wall_time_s = 0;                    // the stepping loop
  double setup_time_s = 0;                   // from the start to the first step: the two below and the rest
  double model_setup_time_s = 0;             // the coordinator's model and initial state
  double handshake_time_s = 0;               // launching (or connecting) and Hello, Init, Restore
  std::uint64_t messages = 0, bytes = 0;
  std::string plot;                          // the PNG, or why there is none
  std::int64_t dynamics_pid = 0, constraint_pid = 0;
  // A scene split into subsystems (docs/scaling.md): their names and their dynamics modules' pids, part
  // by part (dynamics_pid is the first's); empty when the scene is not split.
  std::vector<std::string> subsystems;
  std::vector<std::int64_t> subsystem_pids;
};

/// SIGINT, SIGTERM and SIGHUP ask the run to stop: it ends after the step in progress (or the wait in
/// progress, within 50 ms) with status "interrupted: ...", keeping every committed row, writing
/// summary.json and removing its private ipc folder. For programs that run the coordinator.
void install_interrupt_handlers();
/// The signal that asked to stop, or 0.
int interrupt_signal();
/// Forgets it (a program that runs the coordinator more than once: InterruptScope in command.hpp).
void clear_interrupt();

/// Runs to the end or to the first failure. Results so far are written either way; a failure
/// is in Summary::status (and the return value of main is non-zero). Throws stagger::Error only
/// for bad settings found before anything starts.
Summary run(const RunOptions& options);

/// The velocity-level check warns where max |B v + dPhi/dt| exceeds this fraction of max |v| so far
/// and alternates from step to step (Run::check_velocity).
inline constexpr double kVelocityWarnFraction = 1e-3;

/// "ok_with_warnings: ...": every step was computed, but not every step converged.
inline bool has_warnings(const std::string& status) { return status.rfind("ok_with_warnings", 0) == 0; }
/// The run computed every step: "ok", or "ok" with warnings.
inline bool finished(const std::string& status) { return status == "ok" || has_warnings(status); }

/// Global Richardson extrapolation over RunOptions::extrapolate = L runs (2..4) at h, h/2, ...
/// (out_dir/h, out_dir/h2, out_dir/h4, out_dir/h8), one after the other: writes the Romberg
/// combination of q, v and lambda at their common output times (order 2L on smooth solutions;
/// L = 2: (4 y_{h/2} - y_h) / 3), with Phi and the energy evaluated there. Refused for scenes with
/// events, connected modules, checkpoints and recordings. run() calls it when L > 0.
Summary run_extrapolated(const RunOptions& options);

}  // namespace stagger::coordinator
