// The coordinator's run (METHOD.md section 1; docs/method.md section 4): settings, the initial
// state, the output folder, the two modules, then the steps. The stepping algorithm itself is
// core::Stepper (stagger_core/stepper.hpp), run here over the module links or, on the pass link,
// by the constraint module; this file only wires it and checks and records each committed step.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>

#include "checkpoint.hpp"
#include "coordinator/run.hpp"
#include "modules.hpp"
#include "output.hpp"
#include "ports.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/hermite.hpp"
#include "stagger_core/events.hpp"
#include "stagger_core/model.hpp"
#include "stagger/fault.hpp"
#include "stagger/record.hpp"
#include "stagger/vectors.hpp"
#include "stagger_core/stepper.hpp"
#include "stagger_core/tolerance.hpp"

namespace stagger::coordinator {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

std::string fmt(double x, int digits = 3) {
  std::ostringstream s;
  s.precision(digits);
  s << x;
  return s.str();
}

class Progress {
 public:
  explicit Progress(bool enabled) : enabled_(enabled && ::isatty(STDERR_FILENO)), start_(Clock::now()) {}
  void update(std::int64_t step, std::int64_t steps, double t) {
    if (!enabled_) return;
    const auto now = Clock::now();
    const double elapsed = std::chrono::duration<double>(now - start_).count();
    if (elapsed < 1.0 || now - last_ < std::chrono::milliseconds(250)) return;
    last_ = now;
    const double rate = static_cast<double>(step) / elapsed;
    const double left = rate > 0 ? static_cast<double>(steps - step) / rate : 0.0;
    std::fprintf(stderr, "\r  t = %.3f s, %.0f steps/s, %.1f s left   ", t, rate, left);
    shown_ = true;
  }
  void done() {
    if (shown_) std::fprintf(stderr, "\r%60s\r", "");
  }

 private:
  bool enabled_;
  bool shown_ = false;
  Clock::time_point start_, last_;
};

void require_initial_state(const scene_model::LoadedScene& scene, const scene_model::Model& model,
                           const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t, double tol) {
  if (model.m() == 0) return;
  const Eigen::VectorXd phi = model.phi(q, v, t);
  const Eigen::VectorXd phi_d = model.B_sparse(q, t) * v + model.phi_t(q, t);
  const auto& nh = model.nonholonomic_rows();
  for (int i = 0; i < model.m(); ++i) {
    const double pos = nh[i] ? 0.0 : std::abs(phi[i]);
    const double vel = nh[i] ? std::abs(phi[i]) : std::abs(phi_d[i]);
    if (pos > tol || vel > tol || !std::isfinite(pos) || !std::isfinite(vel)) {
      std::ostringstream msg;
      msg << scene.source << ": the initial state violates constraint row '" << model.row_names()[i] << "': ";
      if (!nh[i]) msg << "|Phi| = " << pos << ", ";
      msg << "|dPhi/dt| = " << vel << " (solver.initial_tolerance " << tol << ")";
      throw Error(ErrorCode::bad_scene, msg.str());
    }
  }
}


// Builds the model and the event monitor; a semantic error names the scene's file and line.
std::unique_ptr<scene_model::Model> make_model(const scene_model::LoadedScene& loaded) {
  try {
    return std::make_unique<scene_model::Model>(loaded.description());
  } catch (const scene_model::SceneError& e) {
    throw Error(ErrorCode::bad_scene, loaded.where(e.path()) + ": " + e.what());
  }
}

std::unique_ptr<scene_model::EventMonitor> make_events(const scene_model::LoadedScene& loaded,
                                                       const scene_model::Model& model) {
  try {
    return std::make_unique<scene_model::EventMonitor>(loaded.description(), model);
  } catch (const scene_model::SceneError& e) {
    throw Error(ErrorCode::bad_scene, loaded.where(e.path()) + ": " + e.what());
  }
}

// The resolved scene, exactly as both modules load it.
void write_resolved_scene(const scene_model::LoadedScene& loaded, const Settings& settings, const std::string& path) {
  scene::Scene resolved = loaded.scene;
  scene::Solver* s = resolved.mutable_solver();
  s->set_constraint_solver(settings.method);
  s->set_eps(settings.eps);
  s->set_step(settings.h);
  s->set_end_time(settings.end_time);
  s->set_tol(settings.tol);
  s->set_max_passes(settings.max_passes);
  s->set_predictor(settings.predictor);
  s->set_output_interval(static_cast<double>(settings.output_stride) * settings.h);
  write_file(path, "# Resolved from " + loaded.source + " with the command-line overrides.\n" + scene_model::to_text(resolved));
}

std::string join_names(const std::vector<std::string>& list, const char* empty) {
  std::string out;
  for (const auto& name : list) out += (out.empty() ? "" : ";") + name;
  return out.empty() ? std::string(empty) : out;
}

// One run: what it was asked, its state between steps, and what it found.
class Run {
 public:
  Run(const RunOptions& options, Clock::time_point setup_start);
  /// Starts the modules, runs the steps; a failure ends up in summary().status.
  void execute();
  /// Stops the modules, draws the plot, writes summary.json.
  void finish();
  const Summary& summary() const { return summary_; }

 private:
  void open_outputs();
  /// The run's first failure becomes its status.
  void fail(const Error& e) {
    if (failed_) return;
    failed_ = true;
    summary_.status = std::string(to_string(e.code())) + ": " + e.what();
  }
  void start();
  void first_row();
  void step_loop();
  void accept(std::int64_t k, double t, const core::StepResult& step);
  void check_finite(std::int64_t k, double t) const;
  void nonconverged(std::int64_t k, double t, const core::StepResult& step);
  void judge();
  void judge_steps();
  void choose_for_tolerance();
  void plan_split();
  void controlled_loop();
  bool locate_event(const core::StepResult& step, double h, double* h_cut);
  /// The time (s) within which an error-controlled step locates an event: rtol max(1 s, |t|) (at least 1e-14 s).
  double event_time_tolerance() const { return std::max(settings_.rtol * std::max(1.0, std::abs(t_committed_)), 1e-14); }
  static constexpr int kMaxEventCuts = 20;
  static constexpr std::int64_t kMaxStepsPerOutput = 100000;  // accepted steps between two output times
  static constexpr std::int64_t kMaxMinHSteps = 100;  // accepted at the minimum h: then the run stops
  static constexpr int kBatch = 1024;  // fixed steps per Step request on the pass link (Step.count)
  static constexpr double kRingingFraction = 0.25;  // check_velocity: the alternating part of B v + dPhi/dt
  static constexpr int kVelocitySettleSteps = 10;  // after an event that added rows (check_velocity)
  static constexpr double kPhiWarnFactor = 100.0;     // with rtol: max |Phi| above this x (atol + rtol) warns
  static constexpr double kRoundingUlps = 8.0;  // the rounding allowed in q - q_predicted (local_error)
  static constexpr double kProjectionTolerance = 1e-12;  // local extrapolation: max |Phi| after its projection
  static constexpr int kProjectionIterations = 3;
  double local_error(const core::StepResult& step) const;
  /// The size of velocity i's coordinate (a rigid body's rotation: 1 rad) at q.
  double coordinate_size(const Eigen::VectorXd& q, int i) const {
    const int j = model_.velocity_coordinate(i);
    return j < 0 ? 1.0 : std::abs(q[j]);
  }
  /// atol + rtol max(|q^n_i|, |q^{n+1}_i|): what the error of velocity i's coordinate is measured by.
  double error_scale(const Eigen::VectorXd& q_next, int i) const {
    return settings_.atol + settings_.rtol * std::max(coordinate_size(q_, i), coordinate_size(q_next, i));
  }
  // Local extrapolation (--rtol with --extrapolate L, docs/method.md 5.10): each step taken L times from the same
  // state, in 2, 4, ..., 2L substeps, combined by the Aitken-Neville tableau, put back on the rows, and both
  // modules restarted from it.
  struct RestartState {
    Eigen::VectorXd q, v, a, lambda;
  };
  void restart_modules(const RestartState& state, std::int64_t k, double t);
  void restart_after_event(std::int64_t k, double t);
  double attempt(std::int64_t k, double t_next, double h, core::StepResult& step);
  double extrapolated_attempt(std::int64_t k, double t_next, double h, core::StepResult& step);
  double dense_error(double h, const RestartState& y) const;
  /// Whether a step between states with accelerations a0 and a1 is interpolated by the quintic Hermite (rows, event
  /// location, dense_error): local extrapolation (whose a is consistent) in a planar scene, both a known.
  bool quintic_between(const Eigen::VectorXd& a0, const Eigen::VectorXd& a1) const {
    return local_extrapolation_ && !model_.spatial() && model_.n() > 0 && a0.size() == model_.n() && a1.size() == model_.n();
  }
  /// Local extrapolation: the substeps of the j-th sequence (1 <= j <= L), 2j: an even number, so that the
  /// trapezoid's undamped alternating error (R(inf) = -1) enters every sequence with the same sign.
  static int substeps(int j) { return 2 * j; }
  void retract(std::int64_t k);
  void settle(std::int64_t k);
  void write_dense(double t, const core::StepResult& step, const std::vector<int>& row_ids, const std::string& fired);
  std::string fire_events(std::int64_t k, double t, const core::Commit& commit);
  void check_velocity(std::int64_t k, double t);
  void checkpoint(std::int64_t k);

  const RunOptions& options_;
  const scene_model::LoadedScene& loaded_;
  Clock::time_point setup_start_, loop_start_;
  Settings settings_;
  std::unique_ptr<scene_model::Model> model_ptr_;  // its active rows change on events
  scene_model::Model& model_;
  std::unique_ptr<scene_model::EventMonitor> events_ptr_;
  scene_model::EventMonitor& events_;
  static constexpr double kT0 = 0.0;
  Summary summary_;
  Totals totals_;
  Eigen::VectorXd q_, v_, lambda_, phi_, q_committed_;
  scene_model::Model::SparseWorkspace rate_jacobian_;  // the velocity-level check's B, its pattern kept
  scene_model::InitialState init_;
  std::optional<Reference> reference_;
  CurveSetup curve_;
  std::string out_dir_, scene_path_;
  std::unique_ptr<OutputLock> lock_;  // out_dir_ is this run's until the Run is gone
  bool energy_ = false;
  std::uint64_t digest_ = 0;
  std::optional<wire::Checkpoint> checkpoint_;
  std::unique_ptr<SummaryFile> summary_file_;
  std::unique_ptr<TrajectoryWriter> writer_;
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> trace_{nullptr, &std::fclose};
  std::unique_ptr<wire::Recorder> recorder_;
  ModuleSet modules_;
  std::unique_ptr<WireDynamics> dynamics_port_;
  std::unique_ptr<SplitDynamics> split_port_;  // a scene split into subsystems: every dynamics module
  std::unique_ptr<WireConstraint> constraint_port_;
  std::unique_ptr<core::StepRunner> runner_;
  PassLinkRunner* pass_link_runner_ = nullptr;  // runner_, when the pass link carries the steps
  // Error-controlled steps (settings_.rtol > 0): the state at the start of the step being accepted,
  // for the rows between its ends, and the next output time's index.
  bool controlled_ = false;
  bool local_extrapolation_ = false;  // --rtol with --extrapolate L
  int levels_ = 0;                    // local extrapolation: L, the sequences of 2, 4, ..., 2L substeps
  RestartState start_, combined_;     // local extrapolation: the committed step's state, and the candidate's
  Eigen::VectorXd a_before_;          // local extrapolation: a at the start of the step just accepted (dense output)
  int last_substep_ = 0;              // local extrapolation: the last substep committed (step k + it)
  double event_inside_h_ = 0.0;       // local extrapolation: > 0, an event fired inside; retake with this h
  Eigen::VectorXd event_q_, event_v_;  // local extrapolation with events: the start of the substep
  double extrapolation_order_ = 2.0;  // the controller's: 2 (error per unit step), 2L - 1 with local extrapolation
  double t_committed_ = 0.0;
  double t_step_ = 0.0;  // the end of the step being judged
  Eigen::VectorXd q_before_, v_before_, lambda_before_;
  Eigen::VectorXd dense_q_, dense_v_, dense_lambda_, dense_phi_;  // write_dense's row
  Eigen::VectorXd v_prev_;  // v^{n-1} for the error estimate, with h_prev_ = t_n - t_{n-1} (0: none)
  double h_prev_ = 0.0;
  double first_nonconverged_t_ = -1.0;  // its t in this process (-1: before a resume, from the step count)
  std::int64_t next_output_ = 1;
  Progress progress_;
  bool failed_ = false;
};

// Module programs and endpoints need sockets: refused where the transport has none, instead of ignored.
const RunOptions& checked_transport(const RunOptions& options) {
  const bool in_process = options.transport == "inproc" || options.transport == "direct";
  if (!in_process) return options;
  const char* flag = !options.constraint_exe.empty()        ? "--constraint-module"
                     : !options.dynamics_exe.empty()        ? "--dynamics-module"
                     : !options.constraint_endpoint.empty() ? "--constraint-endpoint"
                     : !options.dynamics_endpoint.empty()   ? "--dynamics-endpoint"
                                                            : nullptr;
  if (flag) {
    throw Error(ErrorCode::bad_scene, std::string(flag) + " needs a module process and a socket, but --transport " +
                                          options.transport + " runs the built-in modules " +
                                          (options.transport == "inproc" ? "as threads" : "as calls") +
                                          ": use --transport ipc or tcp");
  }
  return options;
}

Run::Run(const RunOptions& options, Clock::time_point setup_start)
    : options_(checked_transport(options)),
      loaded_(options.scene),
      setup_start_(setup_start),
      settings_(resolve_settings(options.scene, options.overrides)),
      model_ptr_(make_model(options.scene)),
      model_(*model_ptr_),
      events_ptr_(make_events(options.scene, model_)),
      events_(*events_ptr_),
      progress_(options.progress) {
  settings_.pass_link = use_pass_link(options, settings_);
  plan_split();
  summary_.scene = loaded_.scene.name().empty() ? "scene" : loaded_.scene.name();
  summary_.method = settings_.method;
  summary_.transport = options.dynamics_endpoint.empty() ? options.transport : "connect";
  summary_.h = settings_.h;
  summary_.end_time = settings_.end_time;
  summary_.eps = settings_.eps;
  summary_.tol = settings_.tol;
  summary_.max_passes = settings_.max_passes;
  summary_.predictor = settings_.predictor;
  summary_.iteration = settings_.newton ? "newton" : "fixed-point";
  summary_.n = model_.n();
  summary_.nq = model_.nq();
  summary_.m = model_.m();
  controlled_ = settings_.rtol > 0.0;
  local_extrapolation_ = controlled_ && options.extrapolate > 0;
  if (local_extrapolation_ && (options.extrapolate < 2 || options.extrapolate > 4)) {
    throw Error(ErrorCode::bad_scene, "--extrapolate " + std::to_string(options.extrapolate) +
                                          " with rtol: local extrapolation has 2, 3 or 4 levels");
  }
  if (local_extrapolation_) {
    levels_ = options.extrapolate;
    extrapolation_order_ = 2.0 * levels_ - 1.0;
    summary_.extrapolation = "local-" + std::to_string(levels_);
  }
  settings_.restart_at_events = controlled_;
  summary_.rtol = settings_.rtol;
  summary_.atol = controlled_ ? settings_.atol : 0.0;
  if (controlled_ && options.checkpoint_every > 0) {
    throw Error(ErrorCode::bad_scene, "--checkpoint-every: not with rtol yet (a checkpoint knows fixed steps only)");
  }

  // Initial state: the scene's q0, v0 (checked), consistent a0 and lambda0.
  q_ = model_.initial_q();
  v_ = model_.initial_v();
  require_initial_state(loaded_, model_, q_, v_, kT0, settings_.initial_tolerance);
  init_ = scene_model::consistent_initial_state(model_, q_, v_, kT0);
  if (model_.m() <= scene_model::kDenseMaxRows) summary_.constraint_rank = scene_model::constraint_rank(model_, q_, kT0);
  if (controlled_) choose_for_tolerance();
  summary_.model_setup_time_s = std::chrono::duration<double>(Clock::now() - setup_start_).count();
  if (!options.reference.empty()) reference_.emplace(options.reference, model_.coordinate_names());
  curve_ = resolve_curve(options);

  out_dir_ = output_dir(options, settings_);
  summary_.out_dir = out_dir_;
  std::error_code ec;
  fs::create_directories(out_dir_, ec);
  if (ec) throw Error(ErrorCode::io, out_dir_ + ": cannot create the output directory: " + ec.message());
  lock_ = std::make_unique<OutputLock>(out_dir_, summary_.scene, options.resume);  // one run per folder
  energy_ = model_.conservative();
  digest_ = scene_model::scene_digest(loaded_.scene);
  if (options.resume) checkpoint_ = read_checkpoint(out_dir_, digest_, settings_);
  open_outputs();
  if (!options.trace.empty()) {
    trace_.reset(std::fopen(options.trace.c_str(), "w"));
    if (!trace_) throw Error(ErrorCode::io, options.trace + ": cannot open the trace for writing");
    std::fprintf(trace_.get(), "module,step,request,request_bytes,reply,reply_bytes\n");
  }
  modules_.dyn.set_trace(trace_.get());
  modules_.con.set_trace(trace_.get());  // the other subsystems' links get it when they are made (start())
  if (options.record) {
    recorder_ = std::make_unique<wire::Recorder>(out_dir_ + "/messages.rec");
    modules_.dyn.set_recorder(recorder_.get());
    modules_.con.set_recorder(recorder_.get());
  }
}

// Subsystems (docs/scaling.md): the parts, checked before any module starts, and what does not go with them yet.
void Run::plan_split() {
  modules_.parts = plan_subsystems(loaded_, model_, options_.subsystems, modules_.interface);
  modules_.even = static_cast<std::uint32_t>(std::max(options_.subsystems, 0));
  if (const std::size_t given = endpoint_list(options_.dynamics_endpoint).size();
      !options_.dynamics_endpoint.empty() && given != modules_.parts.size()) {
    throw Error(ErrorCode::bad_scene, "--dynamics-endpoint: " + std::to_string(given) + " endpoint(s) for " +
                                          std::to_string(modules_.parts.size()) + " dynamics module(s)" +
                                          (modules_.split() ? " (the scene's subsystems, in order: one each)"
                                                            : " (several endpoints are for a scene split into subsystems)"));
  }
  if (!modules_.split()) return;
  const auto refuse = [&](bool given, const std::string& what, const std::string& why) {
    if (given) {
      throw Error(ErrorCode::bad_scene, "a scene split into " + std::to_string(modules_.parts.size()) +
                                            " subsystems: not with " + what + " yet (" + why +
                                            "; docs/scaling.md \"Subsystems\")");
    }
  };
  refuse(options_.record, "--record", "a recording replays one dynamics module");
  settings_.pass_link = false;  // the coordinator sends each pass to every dynamics module at once
  for (const SubsystemPart& part : modules_.parts) summary_.subsystems.push_back(part.name);
}

// With rtol: eps, the pass tolerance and the pass limit from the tolerance and the scene, where not given
// (docs/method.md 5.11). eps only for the staggered family, where it enters the lambda equation alone.
void Run::choose_for_tolerance() {
  const core::ToleranceChoice c =
      core::choose_for_tolerance(model_, q_, kT0, settings_.rtol, settings_.atol, settings_.h);
  summary_.cond_s0 = c.cond_s0;
  const bool staggered = settings_.method.rfind("staggered", 0) == 0;
  if (settings_.eps_given) {
    summary_.eps_choice = "given";
  } else if (!staggered) {
    summary_.eps_choice = "not chosen from rtol for " + settings_.method + ": the scene's or the default";
  } else {
    settings_.eps = c.eps;
    summary_.eps_choice = "rtol: " + c.eps_reason;
  }
  if (settings_.tol_given) {
    summary_.tol_choice = "given";
  } else {
    settings_.tol = c.tol;
    summary_.tol_choice = "rtol: " + c.tol_reason;
  }
  if (!settings_.max_passes_given) settings_.max_passes = std::max(settings_.max_passes, c.max_passes);
  summary_.eps = settings_.eps;
  summary_.tol = settings_.tol;
  summary_.max_passes = settings_.max_passes;
}

// summary.json first (its room reserved), then the resolved scene and trajectory.csv. A failure
// (a full disk) leaves no empty file behind and, where summary.json could be reserved, its reason there.
void Run::open_outputs() {
  summary_file_ = std::make_unique<SummaryFile>(out_dir_ + "/summary.json", summary_.scene);
  try {
    scene_path_ = fs::absolute(out_dir_ + "/scene.pbtxt").string();
    // A resume keeps the run's scene.pbtxt, rewritten only when --end-time moves the end.
    if (!options_.resume || options_.overrides.end_time) write_resolved_scene(loaded_, settings_, scene_path_);
    writer_ = std::make_unique<TrajectoryWriter>(
        out_dir_ + "/trajectory.csv", model_, energy_,
        checkpoint_ ? kT0 + static_cast<double>(checkpoint_->step()) * settings_.h : -1.0);
  } catch (const Error& e) {
    summary_.status = std::string(to_string(e.code())) + ": " + e.what();
    summary_.plot = "skipped";
    try {
      summary_file_->write(summary_);
    } catch (const Error&) {
      std::error_code ec;
      fs::remove(out_dir_ + "/summary.json", ec);  // nothing half-written left
    }
    throw;
  }
}

void Run::execute() {
  try {
    start();
    first_row();
    summary_.setup_time_s = std::chrono::duration<double>(Clock::now() - setup_start_).count();
    loop_start_ = Clock::now();
    step_loop();
    runner_->flush();  // the last commit of the dynamics module
    judge();
  } catch (const Error& e) {
    fail(e);
  } catch (const std::exception& e) {
    failed_ = true;
    summary_.status = std::string("error: ") + e.what();
  }
  // A signal is the cause, whatever failed after it (a module killed by the same Ctrl-C).
  if (failed_ && interrupt_signal() != 0 && summary_.status.rfind("interrupted", 0) != 0) {
    try {
      throw_if_interrupted();
    } catch (const Error& e) {
      summary_.status = std::string("interrupted: ") + e.what() + " after step " + std::to_string(summary_.steps) +
                        " (then: " + summary_.status + ")";
    }
  } else if (failed_ && summary_.status.rfind("interrupted", 0) == 0) {
    summary_.status += " after step " + std::to_string(summary_.steps);
  }
}

// Launch or connect, handshake, and the step runner: the pass link or the stepper over the links.
void Run::start() {
  const Clock::time_point begin = Clock::now();
  start_modules(options_, curve_, scene_path_, settings_.pass_link, modules_);
  summary_.dynamics_pid = modules_.dyn.pid();
  summary_.constraint_pid = modules_.con.pid();
  std::string pids = "coordinator " + std::to_string(::getpid()) + "\ndynamics " + std::to_string(modules_.dyn.pid()) + "\n";
  if (modules_.split()) {
    for (ModuleLink* link : modules_.dynamics()) {
      summary_.subsystem_pids.push_back(link->pid());
      link->set_trace(trace_.get());
    }
    for (std::size_t i = 1; i < modules_.more_dyn.size() + 1; ++i) {
      pids += "dynamics " + std::to_string(summary_.subsystem_pids[i]) + "\n";
    }
  }
  write_file(out_dir_ + "/pids", pids + "constraint " + std::to_string(modules_.con.pid()) + "\n");
  HandshakeData data;
  data.digest = digest_;
  data.n = model_.n();
  data.nq = model_.nq();
  data.m = model_.m();
  data.all_rows = static_cast<int>(model_.all_row_names().size());
  data.h = settings_.h;
  data.t0 = kT0;
  data.settings = &settings_;
  data.timeout = options_.timeout;
  data.curve = &curve_;
  data.q = q_;
  data.v = v_;
  data.a = init_.a;
  data.lambda = init_.lambda;
  data.checkpoint = checkpoint_ ? &*checkpoint_ : nullptr;
  data.model_setup_s = summary_.model_setup_time_s;
  settings_.pass_link = handshake(modules_, data, settings_.pass_link);
  summary_.handshake_time_s = std::chrono::duration<double>(Clock::now() - begin).count();
  summary_.pass_link = settings_.pass_link;  // as agreed in the handshake

  dynamics_port_ = std::make_unique<WireDynamics>(modules_.dyn, model_.nq(), model_.n());
  const core::StepperSettings stepping = core::StepperSettings::of(settings_, settings_.newton);
  if (settings_.pass_link) {
    // The constraint module waits for the dynamics module up to the timeout and reports; the
    // coordinator waits for the whole step twice as long, so that a stuck dynamics module is named
    // by the constraint module, not mistaken for a stuck constraint module.
    modules_.con.set_timeout(2 * options_.timeout);
    auto runner = std::make_unique<PassLinkRunner>(modules_.con, *dynamics_port_, model_);
    runner->report_prediction(controlled_);
    if (options_.transport != "direct") runner->allow_batches(kBatch, options_.transport == "shm");
    pass_link_runner_ = runner.get();
    runner_ = std::move(runner);
  } else {
    constraint_port_ = std::make_unique<WireConstraint>(modules_.con, model_);
    core::DynamicsPort* dynamics = dynamics_port_.get();
    if (modules_.split()) {
      split_port_ = std::make_unique<SplitDynamics>(modules_.dynamics(), modules_.parts, model_.nq(), model_.n(),
                                                    modules_.interface.get(), loaded_.description());
      if (checkpoint_) split_port_->restore_events(std::vector<bool>(checkpoint_->events_fired().begin(), checkpoint_->events_fired().end()));
      dynamics = split_port_.get();
    }
    runner_ = std::make_unique<core::Stepper>(model_, *dynamics, *constraint_port_, stepping);
  }
  if (fault::armed("coordinator")) runner_ = std::make_unique<FaultyRunner>(std::move(runner_));
}

// Step 0 (its row), or the checkpoint's step.
void Run::first_row() {
  const int n = model_.n();
  lambda_ = init_.lambda;
  phi_ = model_.phi(q_, v_, kT0);
  totals_.energy0 = energy_ ? model_.kinetic_energy(v_) + model_.potential_energy(q_, kT0) : 0.0;
  if (checkpoint_) {
    const wire::Checkpoint& c = *checkpoint_;
    q_ = wire::get(c.q(), model_.nq(), "Checkpoint.q");
    v_ = wire::get(c.v(), n, "Checkpoint.v");
    events_.restore(std::vector<bool>(c.events_fired().begin(), c.events_fired().end()), model_);
    lambda_ = wire::get(c.lambda(), model_.m(), "Checkpoint.lambda");
    get_totals(c.totals(), summary_, totals_);
    summary_.steps = c.step();
  } else {
    summary_.max_constraint_violation = model_.m() ? phi_.cwiseAbs().maxCoeff() : 0.0;
    if (energy_) summary_.max_energy_drift = 0.0;
    writer_->row(kT0, q_, v_, lambda_, phi_, model_.active_row_ids(), 0, 0.0, "", totals_.energy0);
    if (reference_) {
      const double err = reference_->error(kT0, q_);
      if (err >= 0) summary_.trajectory_error_max = summary_.trajectory_error_end = err;
    }
  }
  q_committed_ = q_;
}

void Run::step_loop() {
  core::StepResult step;
  // Tests only (docs/protocol.md, fault injection): STAGGER_REJECT_EVERY=N rejects every N-th step once,
  // rolls it back in both modules and runs it again, which must change no bit of the trajectory.
  const char* reject = std::getenv("STAGGER_REJECT_EVERY");
  const std::int64_t reject_every = reject ? std::max<std::int64_t>(0, std::atoll(reject)) : 0;
  // Tests only: STAGGER_VARY_STEPS=1 alternates the step between 2h/3 and 4h/3 (every even step lands on
  // t0 + k h), which all three processes must follow (Predict.h, Pass.h, ConCommit.h, Step.h).
  const bool vary = std::getenv("STAGGER_VARY_STEPS") != nullptr;
  if (controlled_) {
    controlled_loop();
    return;
  }
  for (std::int64_t k = summary_.steps + 1; k <= settings_.steps; ++k) {
    const bool odd = vary && k % 2 == 1;
    const double t = odd ? kT0 + static_cast<double>(k - 1) * settings_.h + settings_.h * 2.0 / 3.0
                         : kT0 + static_cast<double>(k) * settings_.h;
    const double h = !vary ? settings_.h : odd ? settings_.h * 2.0 / 3.0 : settings_.h * 4.0 / 3.0;
    throw_if_interrupted();
    if (pass_link_runner_ && !vary && reject_every == 0) {
      // The steps to the next checkpoint (or the end) go as they are: in batches over shm.
      const std::int64_t every = options_.checkpoint_every;
      pass_link_runner_->plan(every > 0 ? std::min(settings_.steps, (k + every - 1) / every * every) : settings_.steps);
    }
    runner_->step(k, t, h, step);
    if (reject_every > 0 && k % reject_every == 0) {
      runner_->rollback(k);
      ++summary_.rejected_steps;
      runner_->step(k, t, h, step);
    }
    accept(k, t, step);
    progress_.update(k, settings_.steps, t);
    if (options_.checkpoint_every > 0 && k % options_.checkpoint_every == 0 && k < settings_.steps) checkpoint(k);
  }
}

// A step's result: the commit's corrections, the checks, the figures, the events, the row.
void Run::accept(std::int64_t k, double t, const core::StepResult& step) {
  const core::Commit& commit = step.commit;
  if (controlled_) {
    q_before_ = q_;
    v_before_ = v_;
    lambda_before_ = lambda_;
  }
  totals_.projections += commit.projection_iterations;
  summary_.projection_iterations_max = std::max(summary_.projection_iterations_max, commit.projection_iterations);
  // q (+) dq and v + dv where the constraint module corrected them; else the dynamics module's q and v as
  // they are (the same state the module keeps).
  if (commit.dq.size() != 0) model_.integrate(step.q, commit.dq, q_);
  else q_ = step.q;
  if (commit.dv.size() != 0) v_ = step.v + commit.dv;
  else v_ = step.v;
  phi_ = (commit.dq.size() == 0 && commit.dv.size() == 0) ? step.phi : model_.phi(q_, v_, t);
  lambda_ = step.lambda;
  summary_.max_cond_s = std::max(summary_.max_cond_s, step.cond_s);
  check_finite(k, t);
  const int m = model_.m();
  totals_.passes += step.passes;
  summary_.steps = k;
  summary_.passes_max = std::max(summary_.passes_max, step.passes);
  if (!step.converged) nonconverged(k, t, step);
  if (m) summary_.max_constraint_violation = std::max(summary_.max_constraint_violation, phi_.cwiseAbs().maxCoeff());
  double e = 0.0;
  if (energy_) {
    const double kinetic = model_.kinetic_energy(v_);
    e = kinetic + model_.potential_energy(q_, t);
    summary_.max_energy_drift = std::max(*summary_.max_energy_drift, std::abs(e - totals_.energy0));
    summary_.max_kinetic_energy = std::max(summary_.max_kinetic_energy.value_or(0.0), kinetic);
  }
  check_velocity(k, t);
  if (reference_) {
    const double err = reference_->error(t, q_);
    if (err >= 0) {
      summary_.trajectory_error_max = std::max(summary_.trajectory_error_max.value_or(0.0), err);
      summary_.trajectory_error_end = err;
    }
  }
  // The row of this step with the rows it was computed with; then the events at the committed q.
  // (An event below may change the model's rows: only then are they copied.)
  std::vector<int> rows_before;
  if (!events_.empty()) rows_before = model_.active_row_ids();
  const std::vector<int>& row_ids = events_.empty() ? model_.active_row_ids() : rows_before;
  const std::string fired = fire_events(k, t, commit);
  if (local_extrapolation_ && !fired.empty()) restart_after_event(k, t);
  // Rows an event adds start with the velocity they find (a lock's impact is taken up over the next
  // steps): the velocity check waits until they have settled (kVelocitySettleSteps steps in a row
  // within its bound).
  if (!fired.empty()) totals_.velocity_check_wait = kVelocitySettleSteps;
  q_committed_ = q_;
  if (controlled_) {
    write_dense(t, step, row_ids, fired);
  } else if (k % settings_.output_stride == 0 || k == settings_.steps || !fired.empty()) {
    writer_->row(t, q_, v_, lambda_, phi_, row_ids, step.passes, step.cond_s, fired, e);
  }
}

// The velocity-level check (docs/method.md 5.13): on the constraint manifold the committed velocity
// satisfies B v + dPhi/dt = 0 up to the scheme's remainder (eps lambda' for the staggered and penalty
// schemes, the law's for Baumgarte), which is smooth where the steps resolve it. A constraint force that
// oscillates faster than the steps resolve (the self-stress rows of a singular position, soft at eps;
// the one-pass scheme) is not damped by the trapezoid: its rate flips sign from step to step, max |Phi|
// stays small, and the motion drifts off. The first step where max |B v + dPhi/dt| exceeds
// kVelocityWarnFraction of the velocity scale max |v| while its alternating part exceeds
// kRingingFraction of it is kept, and the run's status says it.
void Run::check_velocity(std::int64_t k, double t) {
  if (model_.m() == 0) return;
  summary_.velocity_scale = std::max(summary_.velocity_scale, v_.cwiseAbs().maxCoeff());
  const Eigen::VectorXd rate = scene_model::constraint_rate(model_, q_, v_, t, &rate_jacobian_);
  const double violation = rate.cwiseAbs().maxCoeff();
  // The alternating part: a quarter of the second difference over the last three steps (for a rate
  // that flips its sign each step, its amplitude; for a resolved oscillation of w h = 0.3, 2 % of it).
  const bool history = totals_.rate_1.size() == rate.size() && totals_.rate_2.size() == rate.size();
  const double ringing = history ? 0.25 * (rate - 2.0 * totals_.rate_1 + totals_.rate_2).cwiseAbs().maxCoeff() : 0.0;
  totals_.rate_2.swap(totals_.rate_1);
  totals_.rate_1 = rate;
  const bool beyond = violation > kVelocityWarnFraction * summary_.velocity_scale && ringing > kRingingFraction * violation;
  if (totals_.velocity_check_wait > 0) {
    totals_.velocity_check_wait = beyond ? kVelocitySettleSteps : totals_.velocity_check_wait - 1;
    return;
  }
  summary_.max_velocity_violation = std::max(summary_.max_velocity_violation, violation);
  if (beyond && summary_.first_velocity_step == 0) {
    summary_.first_velocity_step = k;
    summary_.first_velocity_t = t;
    summary_.first_velocity_violation = violation;
  }
}

// A step whose passes did not reach the pass tolerance: counted (the run's status says it at the end),
// or, with --on-nonconverged fail, the run stops here.
void Run::nonconverged(std::int64_t k, double t, const core::StepResult& step) {
  ++summary_.nonconverged_steps;
  if (summary_.first_nonconverged_step == 0) {
    summary_.first_nonconverged_step = k;
    first_nonconverged_t_ = t;
  }
  if (options_.on_nonconverged == "fail") {
    throw Error(ErrorCode::solver_failed, "the passes did not converge: " + std::to_string(step.passes) +
                                              " passes (max_passes " + std::to_string(settings_.max_passes) +
                                              ") without max |Phi^(j) - Phi^(j-1)| <= tol " + fmt(settings_.tol) +
                                              "; --on-nonconverged fail stops the run here", k, t);
  }
}

// The status of a run that finished every step: "ok" only when every step converged (and, with rtol,
// no step was taken at the minimum h with its error above the tolerance).
void Run::judge() {
  judge_steps();
  if (failed_ || summary_.first_velocity_step == 0) return;
  const std::string warning =
      "the velocity-level constraint violation max |B v + dPhi/dt| reached " + fmt(summary_.first_velocity_violation) +
      " at step " + std::to_string(summary_.first_velocity_step) + ", t = " + fmt(summary_.first_velocity_t) + " s (above " +
      fmt(kVelocityWarnFraction) + " of max |v|, " + fmt(summary_.velocity_scale) +
      "; " + fmt(summary_.max_velocity_violation) + " at worst): the constraint forces oscillate faster than the steps "
      "resolve, and the motion from there on may be off its branch (a singular position? lower eps or h, or use "
      "staggered-projected)";
  summary_.status = summary_.status == "ok" ? "ok_with_warnings: " + warning : summary_.status + "; and " + warning;
}

// The status from the steps' own figures: convergence, the minimum step, max |Phi| under rtol.
void Run::judge_steps() {
  const double phi_limit = kPhiWarnFactor * (settings_.atol + settings_.rtol);
  if (!failed_ && controlled_ && summary_.max_constraint_violation > phi_limit) {
    summary_.status = "ok_with_warnings: max |Phi| = " + fmt(summary_.max_constraint_violation) + " exceeds " +
                      fmt(kPhiWarnFactor) + " (atol + rtol) = " + fmt(phi_limit) +
                      ": the constraints drifted beyond the tolerance asked (try staggered-projected, or a smaller eps)";
    return;
  }
  if (!failed_ && summary_.nonconverged_steps == 0 && summary_.min_h_steps > 0) {
    summary_.status = "ok_with_warnings: " + std::to_string(summary_.min_h_steps) +
                      " steps were accepted at the minimum step with their error estimate above rtol " +
                      fmt(settings_.rtol) + " / atol " + fmt(settings_.atol) + ": the tolerance was not met there";
    return;
  }
  if (failed_ || summary_.nonconverged_steps == 0) return;
  const std::int64_t first = summary_.first_nonconverged_step;
  summary_.status = "ok_with_warnings: " + std::to_string(summary_.nonconverged_steps) + " of " +
                    std::to_string(summary_.steps) + " steps did not converge within max_passes " +
                    std::to_string(settings_.max_passes) + " (tol " + fmt(settings_.tol) + ")" +
                    (first > 0 ? ", the first at step " + std::to_string(first) + ", t = " +
                                     fmt(first_nonconverged_t_ >= 0.0 ? first_nonconverged_t_
                                                                        : kT0 + static_cast<double>(first) * settings_.h) +
                                     " s"
                               : std::string()) +
                    ": their results are not the scheme's solution (raise max_passes or tol, lower h, or "
                    "--on-nonconverged fail to stop at the first)";
}

// Error-controlled steps (docs/method.md 5.10): each step is computed with its own h, its local error
// estimated from the predictor's difference, rejected (rolled back in both modules) and retaken
// smaller when the estimate exceeds 1, and the next h chosen by a PI controller (Gustafsson; Hairer
// and Wanner II, IV.2: exponents 0.7/2 and 0.4/2 for the error per unit step, of order 2, safety
// 0.9, growth at most 5, at most 1 right after a rejection, shrink at least 0.2).
void Run::controlled_loop() {
  core::StepResult step;
  const double T = settings_.end_time;
  const double h_min = 1e-12 * std::max(1.0, std::abs(T));
  const double safety = 0.9, shrink_min = 0.2, grow_max = 5.0;
  const double order = extrapolation_order_;  // the error per unit step is O(h^2); with L levels per step O(h^(2L-1))
  double t = t_committed_ = kT0 + 0.0;
  double h = std::min(settings_.h, T - t);
  double err_prev = 1.0;
  bool after_reject = false;
  std::int64_t k = 0;
  int event_cuts = 0;  // retakes of the step in progress to end at an event
  std::int64_t attempts_since_output = 0;
  while (t < T) {
    throw_if_interrupted();
    double t_next = t + h;
    if (t_next >= T || T - t_next < 1e-9 * h) {  // land on T
      t_next = T;
      h = T - t;
    }
    const double err = attempt(k, t_next, h, step);
    if (event_inside_h_ > 0.0) {  // local extrapolation: an event fired inside a substep sequence
      retract(k);
      ++summary_.event_retakes;
      if (++event_cuts > 2 * kMaxEventCuts) {
        throw Error(ErrorCode::solver_failed, "local extrapolation: an event keeps firing inside the step after " +
                                                  std::to_string(event_cuts) + " retakes", k + 1, t_next);
      }
      h = event_inside_h_;
      event_inside_h_ = 0.0;
      continue;
    }
    if (!step.converged && h > h_min) {
      // Passes that did not converge are no solution of the step: a smaller step converges faster.
      retract(k);
      ++summary_.rejected_steps;
      ++summary_.nonconverged_retakes;
      h = std::max(h_min, 0.25 * h);
      after_reject = true;
      continue;
    }
    if (!(err <= 1.0) && h > h_min) {
      retract(k);
      ++summary_.rejected_steps;
      const double shrink = std::isfinite(err) ? safety * std::pow(err, -1.0 / order) : shrink_min;
      h = std::max(h_min, h * std::clamp(shrink, shrink_min, 0.9));
      after_reject = true;
      continue;
    }
    double h_cut = 0.0;
    if (event_cuts < kMaxEventCuts && locate_event(step, h, &h_cut)) {
      retract(k);
      ++summary_.event_retakes;
      ++event_cuts;
      h = h_cut;
      continue;
    }
    event_cuts = 0;
    if (!(err <= 1.0) && ++summary_.min_h_steps >= kMaxMinHSteps) {
      throw Error(ErrorCode::solver_failed, std::to_string(kMaxMinHSteps) + " steps at the minimum step " + fmt(h_min) +
                                                " s with the error estimate above rtol " + fmt(settings_.rtol) +
                                                ": the motion is not resolved here (an impact or a singular position?)",
                  k + 1, t_next);
    }
    settle(k);
    ++k;
    v_prev_ = v_;
    const std::int64_t output_before = next_output_;
    accept(k, t_next, step);
    // Accepted steps that make no headway: stop, as IDA's mxstep does, instead of crawling on.
    attempts_since_output = next_output_ != output_before ? 0 : attempts_since_output + 1;
    if (attempts_since_output > kMaxStepsPerOutput) {
      throw Error(ErrorCode::solver_failed, std::to_string(kMaxStepsPerOutput) + " steps (the last of " + fmt(h) +
                                                " s) without reaching the next output time " +
                                                fmt(kT0 + static_cast<double>(next_output_) * settings_.output_interval) +
                                                " s: the motion is not resolved here (an impact or a singular position?)",
                  k, t_next);
    }
    // After an event (rows or forces changed, v restarted) the v differences begin again.
    h_prev_ = step.commit.events.empty() ? h : 0.0;
    summary_.h_min_used = summary_.h_min_used == 0.0 ? h : std::min(summary_.h_min_used, h);
    summary_.h_max_used = std::max(summary_.h_max_used, h);
    progress_.update(static_cast<std::int64_t>(1000.0 * (t_next - kT0) / (T - kT0)), 1000, t_next);
    const double e = std::max(err, 1e-10);
    const double factor = safety * std::pow(e, -0.7 / order) * std::pow(err_prev, 0.4 / order);
    err_prev = std::max(err, 1e-4);
    h = std::max(h_min, h * std::clamp(factor, shrink_min, after_reject ? 1.0 : grow_max));
    after_reject = false;
    t = t_committed_ = t_next;
  }
}

// One attempt at the step from t_committed_ to t_next into `step`; its error estimate (<= 1: acceptable).
double Run::attempt(std::int64_t k, double t_next, double h, core::StepResult& step) {
  t_step_ = t_next;
  if (local_extrapolation_) return extrapolated_attempt(k, t_next, h, step);
  runner_->step(k + 1, t_next, h, step);
  return local_error(step);
}

// A rejected attempt: both modules back at step k.
void Run::retract(std::int64_t k) {
  if (!local_extrapolation_) {
    runner_->rollback(k + 1);
    return;
  }
  runner_->rollback(k + last_substep_);  // the last substep's commit is dropped; the modules then start over at step k
  restart_modules(start_, k, t_committed_);
}

// An accepted attempt: with local extrapolation both modules restart from the combined state as step k + 1.
void Run::settle(std::int64_t k) {
  if (!local_extrapolation_) return;
  runner_->rollback(k + last_substep_);
  restart_modules(combined_, k + 1, t_step_);
  a_before_ = start_.a;
  start_ = combined_;
}

// Init at step k (docs/protocol.md): the dynamics module takes (q, v, a), the constraint solver restarts from
// lambda at (q, v, t) with lambda_d = 0 (Solver::restart).
// With events, the coordinator's fired flags go along (Init.events_fired): the modules set their rows and forces as
// after them, whatever a substep of the step in progress fired.
void Run::restart_modules(const RestartState& state, std::int64_t k, double t) {
  const std::vector<ModuleLink*> dynamics = modules_.dynamics();
  const std::vector<bool> fired = events_.empty() ? std::vector<bool>() : events_.fired();
  for (std::size_t i = 0; i < dynamics.size(); ++i) {
    if (!modules_.split()) {
      send_init(*dynamics[i], state.q, state.v, state.a, state.lambda, k, t, fired);
      continue;
    }
    // A subsystem's module: its part of the state (the rows are the constraint module's).
    const scene_model::SubsystemIndex& at = modules_.parts[i].index;
    send_init(*dynamics[i], scene_model::gather(state.q, at.q), scene_model::gather(state.v, at.v),
              scene_model::gather(state.a, at.v), Eigen::VectorXd(), k, t, fired);
  }
  send_init(modules_.con, state.q, state.v, state.a, state.lambda, k, t, fired);
}

// Local extrapolation, an event fired at the end of step k (its rows and forces switched in the coordinator's model):
// what the constraint module does after an event in a plain run (restart_at_events, section 5.12), here in the
// coordinator, on the combined state: the plastic impact on the new rows, the consistent a and lambda, and both
// modules restarted from that with the new rows and forces.
void Run::restart_after_event(std::int64_t k, double t) {
  v_ += scene_model::impact_velocity_change(model_, q_, v_, t);
  const scene_model::InitialState consistent = scene_model::consistent_initial_state(model_, q_, v_, t);
  lambda_ = consistent.lambda;
  phi_ = model_.phi(q_, v_, t);
  start_ = RestartState{q_, v_, consistent.a, lambda_};
  restart_modules(start_, k, t);
}

// Local extrapolation (docs/method.md 5.10). From the state of step k (q, v, a, lambda: consistent), the step
// taken L times, the j-th in n_j = 2j substeps of h/n_j (substeps(j)), each with the scheme's passes and commits;
// between two sequences both modules go back to step k (the last substep rolled back, then a restart). The
// trapezoid is symmetric, so y_j = y + c_1 (h/n_j)^2 + c_2 (h/n_j)^4 + ... and the Aitken-Neville tableau
// T_{j,i+1} = T_{j,i} + (T_{j,i} - T_{j-1,i}) / ((n_j/n_{j-i})^2 - 1) eliminates one power per column:
// T_{L,L} is of order 2L in q and v (L = 2: y_2 (+) (y_2 (-) y_1)/3). Only q and v are combined: the
// trapezoid carries an error of alternating sign in a and lambda (R(inf) = -1), which the combination would
// amplify at every step; instead y is projected onto the rows (positions, then velocities) and a and lambda
// are its consistent ones (the index-1 system), from which both modules restart. The estimate is
// T_{L,L} (-) T_{L,L-1} in q per step, the error of the order 2L - 2 value, O(h^(2L-1)).
double Run::extrapolated_attempt(std::int64_t k, double t_next, double h, core::StepResult& step) {
  const double t0 = t_committed_;
  if (start_.q.size() == 0) start_ = RestartState{q_, v_, init_.a, lambda_};
  const int n = model_.n(), levels = levels_;
  // Each sequence's end with its commit's corrections (staggered-projected's projections); a commit that fired an
  // event at the end adds the plastic impact to dv too: v is taken before it (the coordinator applies the impact
  // to the combined state, restart_after_event), as the Hermite of the event location needs.
  std::vector<Eigen::VectorXd> qs(static_cast<std::size_t>(levels)), vs(static_cast<std::size_t>(levels));
  auto corrected = [&](const core::StepResult& r, int j) {
    Eigen::VectorXd& q = qs[static_cast<std::size_t>(j)];
    if (r.commit.dq.size() != 0) model_.integrate(r.q, r.commit.dq, q);
    else q = r.q;
    vs[static_cast<std::size_t>(j)] = r.commit.dv.size() != 0 && r.commit.events.empty() ? Eigen::VectorXd(r.v + r.commit.dv) : r.v;
  };
  int passes = 0;
  bool converged = true;
  for (int j = 1; j <= levels; ++j) {
    if (j > 1) {  // back to step k: the last substep's commit dropped, both modules restarted
      runner_->rollback(k + last_substep_);
      restart_modules(start_, k, t0);
    }
    const int nj = substeps(j);
    for (int i = 1; i <= nj; ++i) {
      const double t_i = i == nj ? t_next : t0 + h * static_cast<double>(i) / static_cast<double>(nj);
      if (!events_.empty()) {  // the substep's start, for an event inside it
        event_q_ = i == 1 ? start_.q : step.q;
        event_v_ = i == 1 ? start_.v : step.v;
      }
      runner_->step(k + i, t_i, h / static_cast<double>(nj), step);
      last_substep_ = i;
      passes += step.passes;
      converged = converged && step.converged;
      if (i < nj && !step.commit.events.empty()) {
        // An event fired inside the step: the modules' rows changed under the sequence, which cannot go on. The
        // step is retaken to end just past the crossing, located on this substep's Hermite.
        const double hs = h / static_cast<double>(nj), t_start = t_i - hs;
        const double at = events_.first_crossing(event_q_, event_v_, step.q, step.v, hs);
        event_inside_h_ = std::min(t_i - t0, (at > 0.0 ? t_start + at * hs : t_i - 0.5 * hs) - t0 + 0.5 * event_time_tolerance());
        step.passes = passes;
        return std::numeric_limits<double>::infinity();
      }
    }
    corrected(step, j - 1);
  }
  step.passes = passes;
  step.converged = converged;
  // The tableau on the tangent space at the finest value (Model::difference: q (-) q_L; v as it is).
  const Eigen::VectorXd& base = qs.back();
  std::vector<Eigen::VectorXd> dq(static_cast<std::size_t>(levels)), tv = std::move(vs);
  for (int j = 0; j < levels; ++j) dq[static_cast<std::size_t>(j)] = model_.difference(qs[static_cast<std::size_t>(j)], base);
  Eigen::VectorXd below;  // T_{L,L-1} in q
  for (int i = 1; i < levels; ++i) {
    if (i == levels - 1) below = dq.back();
    for (int j = levels - 1; j >= i; --j) {
      const double ratio = static_cast<double>(j + 1) / static_cast<double>(j + 1 - i);
      const double factor = ratio * ratio - 1.0;
      const auto u = static_cast<std::size_t>(j), l = static_cast<std::size_t>(j - 1);
      dq[u] += (dq[u] - dq[l]) / factor;
      tv[u] += (tv[u] - tv[l]) / factor;
    }
  }
  const Eigen::VectorXd& top = dq.back();
  double sum = 0.0;
  for (int i = 0; i < n; ++i) {
    const double e = (top[i] - below[i]) / error_scale(base, i);
    sum += e * e;
  }
  RestartState& y = combined_;
  model_.integrate(base, top, y.q);
  y.v = tv.back();
  scene_model::project_position(model_, y.q, t_next, kProjectionTolerance, kProjectionIterations);
  y.v += scene_model::impact_velocity_change(model_, y.q, y.v, t_next);
  const scene_model::InitialState consistent = scene_model::consistent_initial_state(model_, y.q, y.v, t_next);
  y.a = consistent.a;
  y.lambda = consistent.lambda;
  const double err_dense = dense_error(h, y);
  // The step as the run sees it: y, no corrections left to apply.
  step.q = y.q;
  step.v = y.v;
  step.lambda = y.lambda;
  step.phi = model_.phi(y.q, y.v, t_next);
  step.commit = core::Commit{};
  return n == 0 ? 0.0 : std::max(std::sqrt(sum / n), err_dense);
}

// The error of the rows between the ends of a local-extrapolation step (its quintic Hermite, write_dense), as
// ODEX controls its dense output: the quartic Hermites that leave out the second derivative at one end differ
// from the quintic at s = 1/2 by D/64, D = that end's h^2 a less the quartic's (an O(h^5) estimate, of the order
// of the step's own for L = 3); weighted and averaged as the step's estimate. 0 for a spatial scene (cubic rows).
double Run::dense_error(double h, const RestartState& y) const {
  const int n = model_.n();
  if (!quintic_between(start_.a, y.a)) return 0.0;
  double sum = 0.0;
  for (int i = 0; i < n; ++i) {
    const double p0 = q_[i], p1 = y.q[i], m0 = h * v_[i], m1 = h * y.v[i], c0 = h * h * start_.a[i], c1 = h * h * y.a[i];
    // The quartic through p0, m0, c0, p1, m1 has x''(1) = c0 - 12 r1 + 6 r2; the other, by reversing time.
    const double d1 = c1 - (c0 - 12 * (p1 - p0 - m0 - 0.5 * c0) + 6 * (m1 - m0 - c0));
    const double d0 = c0 - (c1 - 12 * (p0 - p1 + m1 - 0.5 * c1) + 6 * (-m0 + m1 - c1));
    const double e = std::max(std::abs(d0), std::abs(d1)) / 64.0 / error_scale(y.q, i);
    sum += e * e;
  }
  return std::sqrt(sum / n);
}

// Event location (docs/method.md 5.12): an event whose residual, interpolated over the step by the cubic
// Hermite of q, crosses earlier than the event time tolerance before the step's end cuts the step: it is
// retaken to end just past the crossing (*h_cut), so that the event fires within the tolerance of its
// time in every process, whatever the steps around it.
bool Run::locate_event(const core::StepResult& step, double h, double* h_cut) {
  if (events_.empty()) return false;
  // Local extrapolation: the quintic Hermite with the consistent a at both ends (as its rows, write_dense).
  const double s = quintic_between(start_.a, combined_.a) ? events_.first_crossing(q_, v_, step.q, step.v, h, &start_.a, &combined_.a)
                           : events_.first_crossing(q_, v_, step.q, step.v, h);
  if (s <= 0.0) return false;
  const double tol_t = event_time_tolerance();
  if ((1.0 - s) * h <= tol_t) return false;
  *h_cut = std::max(1e-12 * std::max(1.0, std::abs(settings_.end_time)), s * h + 0.5 * tol_t);
  return *h_cut < h;
}

// The local error of q per unit step, relative to the tolerance (docs/method.md 5.10): the trapezoid's
// local error -h^3/12 q''' with q''' from the divided differences of the committed v,
// D = (v^{n+1} - v^n)/h - (v^n - v^{n-1})/h_n ~ q''' (h + h_n)/2, so e = -h^3 D / (6 (h + h_n)); on the
// first step and after an event (no v^{n-1} of the same motion) from the predictor, e = (q^{n+1} - q_p)/3
// less its rounding. Weighted by atol + rtol max(|q^n|, |q^{n+1}|), RMS over q, divided by h (s).
// The v differences are immune to the trapezoid's undamped oscillation of a (and lambda), which the
// predictor's h^2/2 a^n carries and which grows as tol/h^2 when h shrinks (measured on the crank).
double Run::local_error(const core::StepResult& step) const {
  const int n = model_.n();
  if (n == 0) return 0.0;
  const double h = t_step_ - t_committed_;
  const bool differences = h_prev_ > 0.0;
  double sum = 0.0;
  // Per velocity: the size of its coordinate (a rigid body's rotation: 1 rad), and the predictor's error on the
  // configuration space (Model::difference: q^{n+1} - q_p in a planar scene).
  const Eigen::VectorXd predicted = differences ? Eigen::VectorXd() : model_.difference(step.q, step.q_predicted);
  for (int i = 0; i < n; ++i) {
    const double scale = error_scale(step.q, i);
    double e = 0.0;
    if (differences) {
      const double D = (step.v[i] - v_[i]) / h - (v_[i] - v_prev_[i]) / h_prev_;
      e = h * h * h * D / (6.0 * (h + h_prev_)) / scale;
    } else {
      const double d = predicted[i];
      const double noise = kRoundingUlps * std::numeric_limits<double>::epsilon() *
                           std::max(coordinate_size(step.q, i), coordinate_size(step.q_predicted, i));
      e = std::copysign(std::max(std::abs(d) - noise, 0.0), d) / 3.0 / scale;
    }
    sum += e * e;
  }
  // Per unit step (the step in seconds): the global error then follows the tolerance (Shampine's error
  // per unit step) instead of going as its 2/3 power.
  return std::sqrt(sum / n) / h;
}

// The rows of an error-controlled run: at the output times inside the step just accepted, by cubic
// Hermite interpolation of q with v at both ends (v from its derivative; lambda linear; with local
// extrapolation the quintic, with a too), and at the step's end when an event fired there or it is the last.
// The row's vectors are members, sized once: a row costs no allocation.
void Run::write_dense(double t, const core::StepResult& step, const std::vector<int>& row_ids, const std::string& fired) {
  const double t0 = t_committed_, h = t - t0;
  const double interval = settings_.output_interval;
  const bool same_rows = lambda_before_.size() == lambda_.size();
  // With local extrapolation q, v and a are of order 2L at both ends: the quintic Hermite (q, v, a at both ends,
  // O(h^6)) instead of the cubic (O(h^4)); a spatial scene's q is on the unit sphere, and keeps the cubic.
  const bool quintic = quintic_between(a_before_, combined_.a);
  // Inside a step that ends at an event, the velocity before the event's impact (section 5.12).
  const Eigen::VectorXd& v_end = fired.empty() ? v_ : step.v;
  for (;; ++next_output_) {
    const double tau = kT0 + static_cast<double>(next_output_) * interval;
    if (tau > t * (1.0 + 1e-14) + 1e-300) break;
    const double s = (tau - t0) / h;
    const double h00 = (2 * s - 3) * s * s + 1, h10 = ((s - 2) * s + 1) * s, h01 = (3 - 2 * s) * s * s, h11 = (s - 1) * s * s;
    const double d00 = 6 * s * (s - 1), d10 = (3 * s - 4) * s + 1, d01 = 6 * s * (1 - s), d11 = (3 * s - 2) * s;
    Eigen::VectorXd& q = dense_q_;
    Eigen::VectorXd& v = dense_v_;
    if (quintic) {  // local extrapolation: a at both ends is the consistent one of an accurate state
      const core::QuinticHermite w(s);
      const Eigen::VectorXd& a0 = a_before_;
      const Eigen::VectorXd& a1 = combined_.a;  // the step's end before an event's impact, as v_end
      q.noalias() = w.p0 * q_before_ + w.p1 * q_ + h * (w.m0 * v_before_ + w.m1 * v_end) + (h * h) * (w.c0 * a0 + w.c1 * a1);
      v.noalias() = (w.dp / h) * (q_ - q_before_) + w.dm0 * v_before_ + w.dm1 * v_end + h * (w.dc0 * a0 + w.dc1 * a1);
    } else if (!model_.spatial()) {
      q.noalias() = h00 * q_before_ + (h10 * h) * v_before_ + h01 * q_ + (h11 * h) * v_end;
      v.noalias() = (d00 / h) * q_before_ + d10 * v_before_ + (d01 / h) * q_ + d11 * v_end;
    } else {  // the Hermite of q with dq/dt at both ends, back on the unit sphere; v linear (docs/method.md 2.3)
      q = h00 * q_before_ + (h10 * h) * model_.coordinate_rate(q_before_, v_before_) + h01 * q_ +
          (h11 * h) * model_.coordinate_rate(q_, v_end);
      model_.normalize(q);
      v.noalias() = (1 - s) * v_before_ + s * v_end;
    }
    if (same_rows) dense_lambda_.noalias() = (1 - s) * lambda_before_ + s * lambda_;
    const Eigen::VectorXd& lambda = same_rows ? dense_lambda_ : lambda_;
    Eigen::VectorXd& phi = dense_phi_;
    model_.phi_into(q, v, tau, phi);
    const double e = energy_ ? model_.kinetic_energy(v) + model_.potential_energy(q, tau) : 0.0;
    if (reference_) {
      const double err = reference_->error(tau, q);
      if (err >= 0) {
        summary_.trajectory_error_max = std::max(summary_.trajectory_error_max.value_or(0.0), err);
        summary_.trajectory_error_end = err;
      }
    }
    const bool at_end = std::abs(tau - t) <= 1e-12 * std::max(1.0, std::abs(t));
    writer_->row(tau, q, v, lambda, phi, row_ids, step.passes, step.cond_s, at_end ? fired : "", e);
    if (at_end) {
      ++next_output_;
      return;
    }
  }
  if (!fired.empty() || t >= settings_.end_time) {
    const double e = energy_ ? model_.kinetic_energy(v_) + model_.potential_energy(q_, t) : 0.0;
    writer_->row(t, q_, v_, lambda_, phi_, row_ids, step.passes, step.cond_s, fired, e);
  }
}

// NaN and divergence checks of the committed state (every step).
void Run::check_finite(std::int64_t k, double t) const {
  for (int i = 0; i < model_.m(); ++i) {
    if (!std::isfinite(phi_[i]) || !std::isfinite(lambda_[i])) {
      throw Error(ErrorCode::solver_failed, "row '" + model_.row_names()[i] + "': Phi = " + fmt(phi_[i]) +
                                                ", lambda = " + fmt(lambda_[i]) + " is not finite", k, t);
    }
  }
  if (!q_.allFinite() || !v_.allFinite()) throw Error(ErrorCode::solver_failed, "q or v is not finite", k, t);
  if (model_.m() && phi_.cwiseAbs().maxCoeff() > settings_.max_violation) {
    Eigen::Index row = 0;
    const double worst = phi_.cwiseAbs().maxCoeff(&row);
    throw Error(ErrorCode::solver_failed, "diverged (unstable): |Phi| of row '" + model_.row_names()[row] + "' = " +
                                              fmt(worst) + " exceeds solver.max_violation " + fmt(settings_.max_violation), k, t);
  }
}

// The coordinator's own event monitor at the committed q; the constraint module must have fired
// the same events. Returns their names ("a;b"), "" for none.
std::string Run::fire_events(std::int64_t k, double t, const core::Commit& commit) {
  if (events_.empty()) return {};
  const std::vector<std::string> fired = events_.update(q_committed_, q_, model_);
  // Local extrapolation's step is the coordinator's combination: the modules were restarted from it (and are again,
  // with these events, restart_after_event); its commit names no events.
  if (!local_extrapolation_ && fired != commit.events) {
    throw Error(ErrorCode::bad_message, modules_.con.describe() + " fired events [" + join_names(commit.events, "none") +
                                            "], the coordinator [" + join_names(fired, "none") + "]", k, t);
  }
  return join_names(fired, "");
}

// Checkpoint: the dynamics module commits explicitly (the same arithmetic as inside Predict),
// both modules report their state, and the file is replaced atomically.
void Run::checkpoint(std::int64_t k) {
  runner_->flush();
  wire::Checkpoint c;
  c.set_scene_digest(digest_);
  c.set_step(k);
  wire::put(q_, c.mutable_q());
  wire::put(v_, c.mutable_v());
  wire::put(lambda_, c.mutable_lambda());
  for (bool fired : events_.fired()) c.add_events_fired(fired);
  put_totals(summary_, totals_, c.mutable_totals());
  c.set_subsystems(options_.subsystems);
  for (ModuleLink* link : modules_.all()) {
    wire::Request snapshot;
    snapshot.mutable_snapshot();
    const wire::Reply state = link->call(snapshot, wire::Reply::kState, "Snapshot", k, kT0 + static_cast<double>(k) * settings_.h);
    *(link == &modules_.dyn ? c.mutable_dynamics() : link == &modules_.con ? c.mutable_constraint() : c.add_more_dynamics()) =
        state.state();
  }
  writer_->flush();
  stamp_checkpoint(settings_, c);
  write_checkpoint(out_dir_, c);
}

void Run::finish() {
  progress_.done();
  if (loop_start_ != Clock::time_point{}) {
    summary_.wall_time_s = std::chrono::duration<double>(Clock::now() - loop_start_).count();
  }
  const double steps = static_cast<double>(summary_.steps);
  summary_.passes_mean = summary_.steps ? static_cast<double>(totals_.passes) / steps : 0.0;
  summary_.projection_iterations_mean = summary_.steps ? static_cast<double>(totals_.projections) / steps : 0.0;
  try {
    writer_->flush();
  } catch (const Error& e) {
    fail(e);
  }
  // Teardown: orderly on success, kill on failure.
  const wire::ChannelStats stats = stop_modules(modules_, failed_);
  summary_.messages = stats.messages;
  summary_.bytes = stats.bytes;
  if (pass_link_runner_) {
    summary_.messages += pass_link_runner_->pass_link_stats().messages;
    summary_.bytes += pass_link_runner_->pass_link_stats().bytes;
  }
  if (options_.plot && summary_.steps > 0) {
    summary_.plot = plot_violation(out_dir_, summary_.scene + " - " + summary_.method + " (h = " + fmt(settings_.h) +
                                                 " s, eps = " + fmt(settings_.eps) + ")", writer_->max_abs_phi_column());
  } else {
    summary_.plot = "skipped";
  }
  summary_file_->write(summary_);
}

}  // namespace

bool use_pass_link(const RunOptions& options, const Settings& settings) {
  const bool connected = !options.dynamics_endpoint.empty() && !options.constraint_endpoint.empty();
  const bool sockets = options.transport == "ipc" || options.transport == "shm" || options.transport == "tcp" ||
                       options.transport == "inproc";
  // A recording needs every message to pass the coordinator.
  return options.pass_link && (connected || sockets) && !settings.newton && !options.record;
}

Summary run(const RunOptions& options) {
  // --extrapolate: Richardson over whole fixed-step runs; with rtol, local extrapolation inside the run.
  if (options.extrapolate > 0 && !(resolve_settings(options.scene, options.overrides).rtol > 0.0)) {
    return run_extrapolated(options);
  }
  Run run(options, Clock::now());
  run.execute();
  run.finish();
  return run.summary();
}

}  // namespace stagger::coordinator
