// The coordinator's stepping loop (METHOD.md section 1): predictor, then passes of
// dynamics -> constraint -> dynamics until max |Phi(q^(k)) - Phi(q^(k-1))| <= tol or max_passes,
// then commit. Per pass: Pass (constraint) and Apply (dynamics), 4 messages. Per step: Predict
// (which carries the previous commit) and ConCommit, 4 more.
#include <stdlib.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <thread>

#include <Eigen/LU>

#include "coordinator/process.hpp"
#include "coordinator/run.hpp"
#include "output.hpp"
#include "stagger_core/events.hpp"
#include "stagger_core/model.hpp"
#include "stagger/channel.hpp"
#include "stagger_core/error.hpp"
#include "stagger/fault.hpp"
#include "stagger/record.hpp"
#include "stagger/vectors.hpp"

namespace stagger::coordinator {

namespace fs = std::filesystem;
using Doubles = google::protobuf::RepeatedField<double>;
using Clock = std::chrono::steady_clock;

namespace {

std::string self_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : exe.parent_path().string();
}

std::string fmt(double x, int digits = 3) {
  std::ostringstream s;
  s.precision(digits);
  s << x;
  return s.str();
}

// CURVE for the modules the coordinator connects to; none for the ones it starts (private
// endpoints only). Off loopback there is no connection in the clear.
struct CurveSetup {
  std::optional<wire::CurveClient> dynamics, constraint;
};

CurveSetup resolve_curve(const RunOptions& options) {
  const bool connect = !options.dynamics_endpoint.empty() || !options.constraint_endpoint.empty();
  const bool keys = !options.curve_key.empty() || !options.dynamics_public_key.empty() ||
                    !options.constraint_public_key.empty();
  if (keys && !connect) {
    throw Error(ErrorCode::bad_scene,
                "--curve-key, --dynamics-public-key and --constraint-public-key are for modules the coordinator "
                "connects to (--dynamics-endpoint, --constraint-endpoint); the modules it starts use private endpoints");
  }
  CurveSetup setup;
  if (keys) {
    if (options.curve_key.empty() || options.dynamics_public_key.empty() || options.constraint_public_key.empty()) {
      throw Error(ErrorCode::bad_scene, "CURVE needs all three of --curve-key, --dynamics-public-key and --constraint-public-key");
    }
    const wire::CurveKeyPair own = wire::read_key_pair(options.curve_key);
    setup.dynamics = wire::CurveClient{own, wire::read_public_key(options.dynamics_public_key)};
    setup.constraint = wire::CurveClient{own, wire::read_public_key(options.constraint_public_key)};
    return setup;
  }
  for (const std::string* endpoint : {&options.dynamics_endpoint, &options.constraint_endpoint}) {
    if (!endpoint->empty() && !wire::is_private_endpoint(*endpoint)) {
      throw Error(ErrorCode::handshake, "refusing to connect in the clear to " + *endpoint +
                                            ": off loopback the coordinator talks to modules only with CURVE "
                                            "(--curve-key, --dynamics-public-key, --constraint-public-key)");
    }
  }
  return setup;
}

// The pass link of a dynamics module the coordinator connects to: beside its endpoint (the same
// host on an OS-chosen port, or the same ipc directory); "" if there is no such place.
std::string pass_endpoint_beside(const std::string& endpoint) {
  if (endpoint.rfind("ipc://", 0) == 0) return endpoint + "-pass";
  if (endpoint.rfind("tcp://", 0) == 0) {
    const auto colon = endpoint.rfind(':');
    if (colon <= 6) return {};
    std::string host = endpoint.substr(6, colon - 6);
    if (const auto semicolon = host.rfind(';'); semicolon != std::string::npos) host = host.substr(semicolon + 1);
    if (host == "localhost") host = "127.0.0.1";  // libzmq binds addresses and interfaces, not names
    return "tcp://" + host + ":*";
  }
  return {};
}

// One module: its process or thread, and the coordinator's socket to it.
class ModuleLink {
 public:
  explicit ModuleLink(std::string role) : role_(std::move(role)) {}
  ~ModuleLink() { join(); }

  void launch_process(const std::string& exe, const std::string& endpoint, const std::string& scene_path) {
    child_ = std::make_unique<ChildProcess>(role_ + " module",
                                            std::vector<std::string>{exe, "--scene", scene_path, "--endpoint", endpoint});
    client_->set_liveness_check([this] { child_->require_alive(); });
  }

  /// While waiting on this link, also watch `other`'s process (on the pass link this module waits
  /// for the other one).
  void watch_also(ModuleLink& other) {
    if (!child_ || !other.child_) return;
    client_->set_liveness_check([this, &other] {
      child_->require_alive();
      other.child_->require_alive();
    });
  }

  void launch_thread(const InprocServer& server, zmq::context_t& ctx, const std::string& endpoint,
                     const std::string& scene_path) {
    thread_ = std::thread([this, server, &ctx, endpoint, scene_path] {
      try {
        wire::ServeOptions serve;
        serve.endpoint = endpoint;
        serve.scene_path = scene_path;
        (void)server(ctx, serve);
      } catch (const std::exception& e) {
        thread_error_ = e.what();
      }
    });
  }

  void open_direct(wire::InPlaceHandler handler) { client_ = std::make_unique<wire::Client>(role_ + " module", std::move(handler)); }

  void open(zmq::context_t& ctx, const std::string& endpoint, bool bind, std::chrono::milliseconds timeout,
            const std::optional<wire::CurveClient>& curve = std::nullopt) {
    client_ = std::make_unique<wire::Client>(ctx, role_ + " module", endpoint, bind, timeout, curve);
    timeout_ = timeout;
  }

  const std::string& endpoint() const { return client_->endpoint(); }
  void set_timeout(std::chrono::milliseconds timeout) {
    client_->set_timeout(timeout);
    timeout_ = timeout;
  }
  std::int64_t pid() const { return child_ ? child_->pid() : static_cast<std::int64_t>(::getpid()); }
  wire::ChannelStats stats() const { return client_ ? client_->stats() : wire::ChannelStats{}; }

  /// Writes a line per call to `trace` (may be null): module, step, request and reply types and
  /// the sizes of their bodies (the envelope's seq excluded).
  void set_trace(std::FILE* trace) { trace_ = trace; }
  void set_recorder(wire::Recorder* recorder) { recorder_ = recorder; }

  /// Sends a request and returns its reply, which must have body `expected`.
  wire::Reply call(wire::Request& request, wire::Reply::BodyCase expected, const char* what, std::int64_t step, double t) {
    wire::Reply reply;
    call_into(request, reply, expected, what, step, t);
    return reply;
  }

  /// The same into `reply`, whose storage a reply of the same type reuses (transport direct).
  void call_into(wire::Request& request, wire::Reply& reply, wire::Reply::BodyCase expected, const char* what,
                 std::int64_t step, double t) {
    bool answered = false;
    try {
      answered = client_->call_into(request, reply);
    } catch (const Error& e) {
      // A dead process (from the liveness check) or a reply that does not parse: say where.
      std::string msg = e.what();
      const std::string own = role_ + " module: ";  // the socket's name, without the pid
      if (msg.rfind(own, 0) == 0) msg = msg.substr(own.size());
      const bool named = msg.rfind("dynamics module (pid", 0) == 0 || msg.rfind("constraint module (pid", 0) == 0;
      throw Error(e.code(), (named ? msg : describe() + ": " + msg) + " during " + what, step, t);
    }
    if (recorder_ && answered) recorder_->write(role_, request, reply);
    if (trace_ && answered) {
      wire::Request req = request;
      wire::Reply rep = reply;
      req.clear_seq();
      rep.clear_seq();
      const auto* req_field = wire::Request::descriptor()->FindFieldByNumber(static_cast<int>(request.body_case()));
      const auto* rep_field = wire::Reply::descriptor()->FindFieldByNumber(static_cast<int>(reply.body_case()));
      std::fprintf(trace_, "%s,%lld,%s,%zu,%s,%zu\n", role_.c_str(), static_cast<long long>(step),
                   req_field ? req_field->name().c_str() : "?", req.ByteSizeLong(),
                   rep_field ? rep_field->name().c_str() : "?", rep.ByteSizeLong());
    }
    if (!answered) {
      if (child_) child_->require_alive();
      throw Error(ErrorCode::timeout, describe() + " did not answer " + what + " within " +
                                          std::to_string(timeout_.count()) + " ms", step, t);
    }
    if (reply.has_error()) {
      // The module's message already says the step and t where it knows them.
      const std::string& code = reply.error().code();
      const ErrorCode c = std::string_view(what) == "Hello" ? ErrorCode::handshake
                          : code == "solver_failed"         ? ErrorCode::solver_failed
                          : code == "bad_message"           ? ErrorCode::bad_message
                          : code == "timeout"               ? ErrorCode::timeout
                                                            : ErrorCode::peer_failed;
      throw Error(c, describe() + " refused " + what + ": " + reply.error().message());
    }
    if (reply.body_case() != expected) {
      throw Error(ErrorCode::bad_message, describe() + " answered " + what + " with the wrong message type (field " +
                                              std::to_string(static_cast<int>(reply.body_case())) + ")", step, t);
    }
  }

  std::string describe() const {
    return child_ ? role_ + " module (pid " + std::to_string(child_->pid()) + ")" : role_ + " module";
  }

  /// Orderly end: Shutdown, then wait for the process (or thread) to go.
  void shutdown() {
    if (client_) {
      wire::Request request;
      request.mutable_shutdown();
      try {
        (void)client_->call(request);
      } catch (const std::exception&) {
        // the module is gone already: nothing to shut down
      }
    }
    if (child_) child_->stop(std::chrono::milliseconds(2000));
  }

  /// Abort: kill the process.
  void kill() {
    if (child_) child_->stop(std::chrono::milliseconds(0));
  }

  void close_socket() { client_.reset(); }
  void join() {
    if (thread_.joinable()) thread_.join();
  }

 private:
  std::string role_;
  std::unique_ptr<wire::Client> client_;
  std::unique_ptr<ChildProcess> child_;
  std::thread thread_;
  std::string thread_error_;
  std::chrono::milliseconds timeout_{0};
  std::FILE* trace_ = nullptr;
  wire::Recorder* recorder_ = nullptr;
};

// Removes the private ipc directory at the end of the run.
struct TempDir {
  std::string path;
  ~TempDir() {
    if (!path.empty()) {
      std::error_code ec;
      fs::remove_all(path, ec);
    }
  }
};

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

}  // namespace

bool use_pass_link(const RunOptions& options, const Settings& settings) {
  const bool connected = !options.dynamics_endpoint.empty() && !options.constraint_endpoint.empty();
  const bool sockets = options.transport == "ipc" || options.transport == "tcp" || options.transport == "inproc";
  // A recording needs every message to pass the coordinator.
  return options.pass_link && (connected || sockets) && !settings.newton && !options.record;
}

Summary run(const RunOptions& options) {
  if (options.extrapolate > 0) return run_extrapolated(options);
  const auto setup_start = Clock::now();
  const scene_model::LoadedScene& loaded = options.scene;
  Settings settings = resolve_settings(loaded, options.overrides);
  settings.pass_link = use_pass_link(options, settings);
  std::unique_ptr<scene_model::Model> model_ptr;
  std::unique_ptr<scene_model::EventMonitor> events_ptr;
  try {
    model_ptr = std::make_unique<scene_model::Model>(loaded.description());
    events_ptr = std::make_unique<scene_model::EventMonitor>(loaded.description(), *model_ptr);
  } catch (const scene_model::SceneError& e) {
    throw Error(ErrorCode::bad_scene, loaded.where(e.path()) + ": " + e.what());
  }
  scene_model::Model& model = *model_ptr;  // its active rows change on events
  scene_model::EventMonitor& events = *events_ptr;
  const int n = model.n();
  int m = model.m();
  const double t0 = 0.0;
  const double h = settings.h;

  Summary summary;
  summary.scene = loaded.scene.name().empty() ? "scene" : loaded.scene.name();
  summary.method = settings.method;
  summary.transport = options.dynamics_endpoint.empty() ? options.transport : "connect";
  summary.h = h;
  summary.end_time = settings.end_time;
  summary.eps = settings.eps;
  summary.tol = settings.tol;
  summary.max_passes = settings.max_passes;
  summary.predictor = settings.predictor;
  summary.iteration = settings.newton ? "newton" : "fixed-point";
  summary.n = n;
  summary.m = m;

  // Initial state: the scene's q0, v0 (checked), consistent a0 and lambda0.
  Eigen::VectorXd q = model.initial_q();
  Eigen::VectorXd v = model.initial_v();
  require_initial_state(loaded, model, q, v, t0, settings.initial_tolerance);
  const scene_model::InitialState init = scene_model::consistent_initial_state(model, q, v, t0);

  std::optional<Reference> reference;
  if (!options.reference.empty()) reference.emplace(options.reference, model.coordinate_names());
  const CurveSetup curve = resolve_curve(options);

  const std::string out_dir = options.out_dir.empty() ? "results/" + summary.scene + "-" + settings.method : options.out_dir;
  summary.out_dir = out_dir;
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) throw Error(ErrorCode::io, out_dir + ": cannot create the output directory: " + ec.message());
  // The resolved scene, exactly as both modules load it.
  const std::string scene_path = fs::absolute(out_dir + "/scene.pbtxt").string();
  {
    scene::Scene resolved = loaded.scene;
    scene::Solver* s = resolved.mutable_solver();
    s->set_constraint_solver(settings.method);
    s->set_eps(settings.eps);
    s->set_step(h);
    s->set_end_time(settings.end_time);
    s->set_tol(settings.tol);
    s->set_max_passes(settings.max_passes);
    s->set_predictor(settings.predictor);
    s->set_output_interval(static_cast<double>(settings.output_stride) * h);
    std::ofstream out(scene_path);
    out << "# Resolved from " << loaded.source << " with the command-line overrides.\n" << scene_model::to_text(resolved);
    if (!out) throw Error(ErrorCode::io, scene_path + ": cannot write the resolved scene");
  }

  const bool energy = model.conservative();
  const std::uint64_t digest = scene_model::scene_digest(loaded.scene);
  std::optional<wire::Checkpoint> checkpoint;
  if (options.resume) {
    std::ifstream in(out_dir + "/checkpoint.pb", std::ios::binary);
    checkpoint.emplace();
    if (!in || !checkpoint->ParseFromIstream(&in)) {
      throw Error(ErrorCode::bad_scene, out_dir + "/checkpoint.pb: missing or unreadable: nothing to resume");
    }
    if (checkpoint->scene_digest() != digest) {
      throw Error(ErrorCode::bad_scene, out_dir + "/checkpoint.pb: written for another scene (digest differs)");
    }
  }
  TrajectoryWriter writer(out_dir + "/trajectory.csv", model, energy,
                          checkpoint ? t0 + static_cast<double>(checkpoint->step()) * h : -1.0);

  std::unique_ptr<std::FILE, int (*)(std::FILE*)> trace(nullptr, &std::fclose);
  if (!options.trace.empty()) {
    trace.reset(std::fopen(options.trace.c_str(), "w"));
    if (!trace) throw Error(ErrorCode::io, options.trace + ": cannot open the trace for writing");
    std::fprintf(trace.get(), "module,step,request,request_bytes,reply,reply_bytes\n");
  }
  zmq::context_t ctx(1);
  ModuleLink dyn("dynamics"), con("constraint");
  dyn.set_trace(trace.get());
  con.set_trace(trace.get());
  std::unique_ptr<wire::Recorder> recorder;
  if (options.record) {
    recorder = std::make_unique<wire::Recorder>(out_dir + "/messages.rec");
    dyn.set_recorder(recorder.get());
    con.set_recorder(recorder.get());
  }
  TempDir ipc_dir;
  bool failed = false;
  Progress progress(options.progress);
  std::int64_t passes_total = 0;
  std::int64_t projections_total = 0;
  std::uint64_t pass_link_messages = 0, pass_link_bytes = 0;  // counted by the constraint module
  std::int64_t k = 0;
  Clock::time_point loop_start;

  try {
    // ---- launch or connect, then handshake ----
    if (!options.dynamics_endpoint.empty() || !options.constraint_endpoint.empty()) {
      if (options.dynamics_endpoint.empty() || options.constraint_endpoint.empty()) {
        throw Error(ErrorCode::bad_scene, "--dynamics-endpoint and --constraint-endpoint go together");
      }
      dyn.open(ctx, options.dynamics_endpoint, false, options.timeout, curve.dynamics);
      con.open(ctx, options.constraint_endpoint, false, options.timeout, curve.constraint);
    } else if (options.transport == "direct") {
      if (!options.direct_dynamics || !options.direct_constraint) {
        throw Error(ErrorCode::bad_scene, "transport direct is not available in this program");
      }
      dyn.open_direct(options.direct_dynamics(scene_path));
      con.open_direct(options.direct_constraint(scene_path));
    } else if (options.transport == "inproc") {
      if (!options.inproc_dynamics || !options.inproc_constraint) {
        throw Error(ErrorCode::bad_scene, "transport inproc is not available in this program");
      }
      static std::atomic<int> counter{0};
      const std::string id = std::to_string(::getpid()) + "-" + std::to_string(counter++);
      dyn.open(ctx, "inproc://stagger-dynamics-" + id, true, options.timeout);
      con.open(ctx, "inproc://stagger-constraint-" + id, true, options.timeout);
      dyn.launch_thread(options.inproc_dynamics, ctx, dyn.endpoint(), scene_path);
      con.launch_thread(options.inproc_constraint, ctx, con.endpoint(), scene_path);
    } else if (options.transport == "ipc" || options.transport == "tcp") {
      std::string dyn_ep = "tcp://127.0.0.1:*", con_ep = "tcp://127.0.0.1:*";
      if (options.transport == "ipc") {
        char tmpl[] = "/tmp/stagger-XXXXXX";  // mkdtemp: mode 0700, private to this user
        if (!::mkdtemp(tmpl)) throw Error(ErrorCode::io, "cannot create a private ipc directory in /tmp");
        ipc_dir.path = tmpl;
        dyn_ep = "ipc://" + ipc_dir.path + "/dynamics";
        con_ep = "ipc://" + ipc_dir.path + "/constraint";
      }
      dyn.open(ctx, dyn_ep, true, options.timeout);
      con.open(ctx, con_ep, true, options.timeout);
      const std::string dir = self_dir();
      dyn.launch_process(options.dynamics_exe.empty() ? dir + "/dynamics_module" : options.dynamics_exe, dyn.endpoint(), scene_path);
      con.launch_process(options.constraint_exe.empty() ? dir + "/constraint_module" : options.constraint_exe, con.endpoint(), scene_path);
    } else {
      throw Error(ErrorCode::bad_scene, "--transport: '" + options.transport + "' is not one of ipc, tcp, inproc, direct");
    }
    summary.dynamics_pid = dyn.pid();
    summary.constraint_pid = con.pid();
    // The pass link: the dynamics module binds it, the constraint module connects to it.
    std::string peer_endpoint;
    if (settings.pass_link) {
      if (!options.dynamics_endpoint.empty()) peer_endpoint = pass_endpoint_beside(options.dynamics_endpoint);
      else if (options.transport == "ipc") peer_endpoint = "ipc://" + ipc_dir.path + "/pass";
      else if (options.transport == "tcp") peer_endpoint = "tcp://127.0.0.1:*";
      else peer_endpoint = "inproc://" + dyn.endpoint().substr(std::string("inproc://").size()) + "-pass";
      if (peer_endpoint.empty()) settings.pass_link = false;
      con.watch_also(dyn);
    }
    {
      std::ofstream pids(out_dir + "/pids");
      pids << "coordinator " << ::getpid() << "\ndynamics " << dyn.pid() << "\nconstraint " << con.pid() << "\n";
    }

    for (auto* link : {&dyn, &con}) {
      wire::Request request;
      wire::Hello* hello = request.mutable_hello();
      hello->set_protocol_version(wire::kProtocolVersion);
      hello->set_expected_role(link == &dyn ? "dynamics" : "constraint");
      hello->set_scene_digest(digest);
      hello->set_n(n);
      hello->set_m(m);
      hello->set_h(h);
      hello->set_t0(t0);
      hello->set_method(settings.method);
      hello->set_eps(settings.eps);
      if (!peer_endpoint.empty()) {
        hello->set_peer_endpoint(peer_endpoint);
        hello->set_peer_timeout_ms(static_cast<std::uint32_t>(options.timeout.count()));
        // With CURVE the pass link is CURVE too: the dynamics module admits the constraint
        // module's key, which connects with its own key pair to the dynamics module's.
        if (curve.dynamics && link == &dyn) hello->set_peer_client_key(curve.constraint->server_public_key);
        if (curve.dynamics && link == &con) hello->set_peer_server_key(curve.dynamics->server_public_key);
      }
      if (link == &con) {
        (*hello->mutable_parameters())["gamma"] = settings.gamma;
        (*hello->mutable_parameters())["alpha"] = settings.alpha;
        (*hello->mutable_parameters())["beta"] = settings.beta;
      }
      const wire::Reply reply = link->call(request, wire::Reply::kHello, "Hello", -1, t0);
      const wire::HelloReply& r = reply.hello();
      if (link == &dyn && !peer_endpoint.empty()) {
        // A dynamics module that does not offer the pass link: every pass goes through here.
        peer_endpoint = r.peer_endpoint();  // with the OS-chosen port
        if (peer_endpoint.empty()) settings.pass_link = false;
      }
      // A constraint module of the user's own that does not speak Step: the same.
      if (link == &con && !r.pass_link()) settings.pass_link = false;
      if (r.protocol_version() != wire::kProtocolVersion || r.role() != hello->expected_role() ||
          r.scene_digest() != digest || r.n() != n || r.m() != m) {
        throw Error(ErrorCode::handshake, link->describe() + ": HelloReply does not match (role '" + r.role() +
                                              "', protocol " + std::to_string(r.protocol_version()) + ", n " +
                                              std::to_string(r.n()) + ", m " + std::to_string(r.m()) + ")");
      }
      wire::Request init_request;
      wire::Init* in = init_request.mutable_init();
      wire::put(q, in->mutable_q());
      wire::put(v, in->mutable_v());
      wire::put(init.a, in->mutable_a());
      wire::put(init.lambda, in->mutable_lambda());
      link->call(init_request, wire::Reply::kAck, "Init", 0, t0);
      if (checkpoint) {
        wire::Request restore;
        *restore.mutable_restore()->mutable_state() = link == &dyn ? checkpoint->dynamics() : checkpoint->constraint();
        link->call(restore, wire::Reply::kAck, "Restore", checkpoint->step(), t0);
      }
    }

    summary.pass_link = settings.pass_link;  // as agreed in the handshake
    // On the pass link the constraint module waits for the dynamics module up to the timeout and
    // reports; the coordinator waits for the whole step twice as long, so that a stuck dynamics
    // module is named by the constraint module, not mistaken for a stuck constraint module.
    if (settings.pass_link) con.set_timeout(2 * options.timeout);
    // ---- step 0, or the checkpoint's step ----
    Eigen::VectorXd lambda = init.lambda;
    Eigen::VectorXd phi = model.phi(q, v, t0);
    double energy0 = energy ? model.kinetic_energy(v) + model.potential_energy(q, t0) : 0.0;
    std::int64_t k_first = 1;
    auto optional_of = [](double x) { return std::isnan(x) ? std::optional<double>() : std::optional<double>(x); };
    auto value_of = [](const std::optional<double>& x) { return x ? *x : std::nan(""); };
    if (checkpoint) {
      const wire::Checkpoint& c = *checkpoint;
      q = wire::get(c.q(), n, "Checkpoint.q");
      v = wire::get(c.v(), n, "Checkpoint.v");
      events.restore(std::vector<bool>(c.events_fired().begin(), c.events_fired().end()), model);
      m = model.m();
      lambda = wire::get(c.lambda(), m, "Checkpoint.lambda");
      const auto& a = c.accumulators();
      if (a.size() != 11) throw Error(ErrorCode::bad_scene, out_dir + "/checkpoint.pb: accumulators has " + std::to_string(a.size()) + " entries, expected 11");
      passes_total = static_cast<std::int64_t>(a[0]);
      projections_total = static_cast<std::int64_t>(a[1]);
      summary.passes_max = static_cast<int>(a[2]);
      summary.nonconverged_steps = static_cast<std::int64_t>(a[3]);
      summary.max_constraint_violation = a[4];
      summary.max_energy_drift = optional_of(a[5]);
      summary.trajectory_error_max = optional_of(a[6]);
      summary.trajectory_error_end = optional_of(a[7]);
      summary.max_cond_s = a[8];
      summary.projection_iterations_max = static_cast<int>(a[9]);
      energy0 = a[10];
      summary.steps = c.step();
      k_first = c.step() + 1;
    } else {
      summary.max_constraint_violation = m ? phi.cwiseAbs().maxCoeff() : 0.0;
      if (energy) summary.max_energy_drift = 0.0;
      writer.row(t0, q, v, lambda, phi, model.active_row_ids(), 0, 0.0, "", energy0);
      if (reference) {
        const double err = reference->error(t0, q);
        if (err >= 0) summary.trajectory_error_max = summary.trajectory_error_end = err;
      }
    }
    // Checkpoint: the dynamics module commits explicitly (the same arithmetic as inside Predict),
    // both modules report their state, and the file is replaced atomically.
    auto write_checkpoint = [&](std::int64_t step, wire::ConCommitted& pending_commit, bool& pending_flag) {
      if (pending_flag) {
        wire::Request commit;
        wire::Commit* c = commit.mutable_commit();
        *c->mutable_dq() = pending_commit.dq();
        *c->mutable_dv() = pending_commit.dv();
        *c->mutable_f() = pending_commit.f();
        const double t = t0 + static_cast<double>(step) * h;
        dyn.call(commit, wire::Reply::kAck, "Commit", step, t);
        pending_flag = false;
      }
      wire::Checkpoint c;
      c.set_scene_digest(digest);
      c.set_step(step);
      wire::put(q, c.mutable_q());
      wire::put(v, c.mutable_v());
      wire::put(lambda, c.mutable_lambda());
      for (bool fired : events.fired()) c.add_events_fired(fired);
      for (double x : {static_cast<double>(passes_total), static_cast<double>(projections_total),
                       static_cast<double>(summary.passes_max), static_cast<double>(summary.nonconverged_steps),
                       summary.max_constraint_violation, value_of(summary.max_energy_drift),
                       value_of(summary.trajectory_error_max), value_of(summary.trajectory_error_end), summary.max_cond_s,
                       static_cast<double>(summary.projection_iterations_max), energy0}) {
        c.add_accumulators(x);
      }
      for (auto* link : {&dyn, &con}) {
        wire::Request snapshot;
        snapshot.mutable_snapshot();
        const wire::Reply state = link->call(snapshot, wire::Reply::kState, "Snapshot", step, t0 + static_cast<double>(step) * h);
        *(link == &dyn ? c.mutable_dynamics() : c.mutable_constraint()) = state.state();
      }
      writer.flush();
      const std::string tmp = out_dir + "/checkpoint.pb.tmp";
      {
        std::ofstream file(tmp, std::ios::binary | std::ios::trunc);
        if (!file || !c.SerializeToOstream(&file)) throw Error(ErrorCode::io, tmp + ": cannot write the checkpoint");
      }
      fs::rename(tmp, out_dir + "/checkpoint.pb");
    };

    summary.setup_time_s = std::chrono::duration<double>(Clock::now() - setup_start).count();
    loop_start = Clock::now();
    Eigen::VectorXd q_committed = q;
    wire::ConCommitted pending;  // the constraint module's corrections of the last step
    bool have_pending = false;
    // The messages of the pass loop, kept from pass to pass and step to step: on transport direct
    // a reply of the same type reuses their storage, so a pass allocates no message.
    wire::Request pass_request, apply_request, commit_request;
    wire::Reply point, force, committed;
    for (k = k_first; k <= settings.steps; ++k) {
      const double t = t0 + static_cast<double>(k) * h;
      fault::at_step("coordinator", k);
      int passes = 0;
      double step_cond_s = 0.0;
      bool converged = settings.max_passes == 1;
      Eigen::VectorXd qk, vk, phi_k;
      if (settings.pass_link) {
        // The constraint module runs the passes with the dynamics module directly.
        wire::Request request;
        wire::Step* st = request.mutable_step();
        st->set_step(k);
        st->set_t(t);
        st->set_predictor(settings.predictor);
        st->set_tol(settings.tol);
        st->set_max_passes(settings.max_passes);
        st->set_commit_previous(have_pending);
        wire::Reply reply;
        try {
          reply = con.call(request, wire::Reply::kStepDone, "Step", k, t);
        } catch (const Error& e) {
          // A failure on the pass link is the dynamics module's: name it, with its pid.
          const std::string what = e.what();
          const std::string refused = con.describe() + " refused Step: ";
          if (what.find("pass link") != std::string::npos && what.rfind(refused, 0) == 0) {
            throw Error(e.code(), dyn.describe() + " " + what.substr(refused.size()) + " (reported by the " + con.describe() + ")");
          }
          throw;
        }
        const wire::StepDone& done = reply.step_done();
        qk = wire::get(done.q(), n, "StepDone.q");
        vk = wire::get(done.v(), n, "StepDone.v");
        lambda = wire::get(done.lambda(), m, "StepDone.lambda");
        phi_k = model.phi(qk, vk, t);
        passes = done.passes();
        converged = done.converged();
        step_cond_s = done.cond_s();
        summary.max_cond_s = std::max(summary.max_cond_s, step_cond_s);
        pass_link_messages += done.messages();
        pass_link_bytes += done.bytes();
        pending = done.committed();
        have_pending = true;
      } else {
        // Predictor (carrying the commit of step k-1).
        wire::Request predict;
        wire::Predict* p = predict.mutable_predict();
        p->set_step(k);
        p->set_t(t);
        p->set_predictor(settings.predictor);
        if (have_pending) {
          p->set_commit_previous(true);
          *p->mutable_dq() = pending.dq();
          *p->mutable_dv() = pending.dv();
          *p->mutable_f() = pending.f();
        }
        dyn.call_into(predict, point, wire::Reply::kPoint, "Predict", k, t);
        Eigen::VectorXd phi_prev = model.phi(wire::get(point.point().q(), n, "DynPoint.q"),
                                             wire::get(point.point().v(), n, "DynPoint.v"), t);
        // One pass of each module: constraint at the point, then dynamics with the given force.
        // The point is handed over, not copied: no caller reads it after its pass.
        auto constraint_pass = [&](wire::DynPoint* at) -> wire::Reply& {
          wire::Pass* pass = pass_request.mutable_pass();
          pass->set_step(k);
          pass->set_t(t);
          pass->mutable_point()->Swap(at);
          con.call_into(pass_request, force, wire::Reply::kForce, "Pass", k, t);
          step_cond_s = std::max(step_cond_s, force.force().cond_s());
          summary.max_cond_s = std::max(summary.max_cond_s, step_cond_s);
          return force;
        };
        auto dynamics_apply = [&](Doubles* f) {  // f is handed over too
          apply_request.mutable_apply()->mutable_f()->Swap(f);
          dyn.call_into(apply_request, point, wire::Reply::kPoint, "Apply", k, t);
          wire::get_into(point.point().q(), n, "DynPoint.q", qk);
          wire::get_into(point.point().v(), n, "DynPoint.v", vk);
          phi_k = model.phi(qk, vk, t);
        };
        if (!settings.newton) {
          // Block Gauss-Seidel between the modules (METHOD.md section 1, step 5).
          for (;;) {
            ++passes;
            wire::Reply& forces = constraint_pass(point.mutable_point());
            dynamics_apply(forces.mutable_force()->mutable_f());
            wire::get_into(forces.force().lambda(), m, "ConForce.lambda", lambda);
            if (passes >= settings.max_passes) {
              if (passes > 1) converged = (phi_k - phi_prev).lpNorm<Eigen::Infinity>() <= settings.tol;
              break;
            }
            if ((phi_k - phi_prev).lpNorm<Eigen::Infinity>() <= settings.tol) {
              converged = true;
              break;
            }
            phi_prev = phi_k;
          }
        } else {
          // Newton on the coupled system, in the unknowns x = (qh, vh) of the pass point: one pass maps
          // x to G(x) (constraint module at x, then dynamics with Q at x), and the fixed-point loop
          // above iterates x <- G(x). Newton solves G(x) - x = 0 with a forward-difference Jacobian
          // (2n evaluations of G, each Evaluate + Pass + Apply). A "pass" is one Newton iteration.
          auto evaluate = [&](const Eigen::VectorXd& xq, const Eigen::VectorXd& xv) {
            wire::Request request;
            wire::put(xq, request.mutable_evaluate()->mutable_q());
            wire::put(xv, request.mutable_evaluate()->mutable_v());
            return dyn.call(request, wire::Reply::kPoint, "Evaluate", k, t);
          };
          auto stack = [&](const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
            Eigen::VectorXd x(2 * n);
            x << a, b;
            return x;
          };
          Eigen::VectorXd x = stack(wire::get(point.point().q(), n, "DynPoint.q"), wire::get(point.point().v(), n, "DynPoint.v"));
          wire::Reply at = point;  // the DynPoint at x
          for (;;) {
            ++passes;
            wire::Reply& forces = constraint_pass(at.mutable_point());
            dynamics_apply(forces.mutable_force()->mutable_f());
            lambda = wire::get(forces.force().lambda(), m, "ConForce.lambda");
            const Eigen::VectorXd r = stack(qk, vk) - x;
            const bool small = (phi_k - phi_prev).lpNorm<Eigen::Infinity>() <= settings.tol;
            if (small || passes >= settings.max_passes) {
              converged = small || settings.max_passes == 1;
              break;  // the modules hold the pass just made: commit it
            }
            Eigen::MatrixXd J(2 * n, 2 * n);
            for (int j = 0; j < 2 * n; ++j) {
              const double d = 1e-7 * (1.0 + std::abs(x[j]));
              Eigen::VectorXd xj = x;
              xj[j] += d;
              wire::Reply pj = evaluate(xj.head(n), xj.tail(n));
              dynamics_apply(constraint_pass(pj.mutable_point()).mutable_force()->mutable_f());
              J.col(j) = (stack(qk, vk) - xj - r) / d;
            }
            x -= J.fullPivLu().solve(r);
            phi_prev = model.phi(x.head(n), x.tail(n), t);
            at = evaluate(x.head(n), x.tail(n));
          }
        }
        // Commit in the constraint module; it may return corrections of q and v.
        wire::ConCommit* c = commit_request.mutable_con_commit();
        c->set_step(k);
        c->set_t(t);
        wire::put(qk, c->mutable_q());
        wire::put(vk, c->mutable_v());
        con.call_into(commit_request, committed, wire::Reply::kCommitted, "ConCommit", k, t);
        pending.Swap(committed.mutable_committed());  // the old one's storage goes back for the next step
        have_pending = true;
      }
      projections_total += pending.projection_iterations();
      summary.projection_iterations_max = std::max(summary.projection_iterations_max, pending.projection_iterations());
      q = qk + wire::get_or_zero(pending.dq(), n, "ConCommitted.dq");
      v = vk + wire::get_or_zero(pending.dv(), n, "ConCommitted.dv");
      phi = (pending.dq().empty() && pending.dv().empty()) ? phi_k : model.phi(q, v, t);
      for (int i = 0; i < m; ++i) {
        if (!std::isfinite(phi[i]) || !std::isfinite(lambda[i])) {
          throw Error(ErrorCode::solver_failed, "row '" + model.row_names()[i] + "': Phi = " + fmt(phi[i]) +
                                                    ", lambda = " + fmt(lambda[i]) + " is not finite", k, t);
        }
      }
      if (!q.allFinite() || !v.allFinite()) throw Error(ErrorCode::solver_failed, "q or v is not finite", k, t);
      if (m && phi.cwiseAbs().maxCoeff() > settings.max_violation) {
        Eigen::Index row = 0;
        const double worst = phi.cwiseAbs().maxCoeff(&row);
        throw Error(ErrorCode::solver_failed, "diverged (unstable): |Phi| of row '" + model.row_names()[row] + "' = " +
                                                  fmt(worst) + " exceeds solver.max_violation " + fmt(settings.max_violation), k, t);
      }
      passes_total += passes;
      summary.steps = k;
      summary.passes_max = std::max(summary.passes_max, passes);
      if (!converged) ++summary.nonconverged_steps;
      if (m) summary.max_constraint_violation = std::max(summary.max_constraint_violation, phi.cwiseAbs().maxCoeff());
      double e = 0.0;
      if (energy) {
        e = model.kinetic_energy(v) + model.potential_energy(q, t);
        summary.max_energy_drift = std::max(*summary.max_energy_drift, std::abs(e - energy0));
      }
      if (reference) {
        const double err = reference->error(t, q);
        if (err >= 0) {
          summary.trajectory_error_max = std::max(summary.trajectory_error_max.value_or(0.0), err);
          summary.trajectory_error_end = err;
        }
      }
      // Output of this step with the rows it was computed with; then the events at the committed q.
      // The rows this step was computed with (an event below may change the model's).
      const std::vector<int> row_ids_before = events.empty() ? std::vector<int>() : model.active_row_ids();
      const std::vector<int>& row_ids = events.empty() ? model.active_row_ids() : row_ids_before;
      std::string fired_names;
      if (!events.empty()) {
        const std::vector<std::string> fired = events.update(q_committed, q, model);
        std::vector<std::string> reported(pending.events().begin(), pending.events().end());
        if (fired != reported) {
          auto join = [](const std::vector<std::string>& list) {
            std::string out;
            for (const auto& name : list) out += (out.empty() ? "" : ";") + name;
            return out.empty() ? std::string("none") : out;
          };
          throw Error(ErrorCode::bad_message, con.describe() + " fired events [" + join(reported) +
                                                  "], the coordinator [" + join(fired) + "]", k, t);
        }
        for (const auto& name : fired) fired_names += (fired_names.empty() ? "" : ";") + name;
      }
      q_committed = q;
      if (k % settings.output_stride == 0 || k == settings.steps || !fired_names.empty()) {
        writer.row(t, q, v, lambda, phi, row_ids, passes, step_cond_s, fired_names, e);
      }
      m = model.m();
      progress.update(k, settings.steps, t);
      if (options.checkpoint_every > 0 && k % options.checkpoint_every == 0 && k < settings.steps) {
        write_checkpoint(k, pending, have_pending);
      }
    }
    // The last commit of the dynamics module.
    if (have_pending) {
      wire::Request commit;
      wire::Commit* c = commit.mutable_commit();
      *c->mutable_dq() = pending.dq();
      *c->mutable_dv() = pending.dv();
      *c->mutable_f() = pending.f();
      dyn.call(commit, wire::Reply::kAck, "Commit", settings.steps, t0 + static_cast<double>(settings.steps) * h);
    }
  } catch (const Error& e) {
    failed = true;
    summary.status = std::string(to_string(e.code())) + ": " + e.what();
  } catch (const std::exception& e) {
    failed = true;
    summary.status = std::string("error: ") + e.what();
  }
  progress.done();
  if (loop_start != Clock::time_point{}) {
    summary.wall_time_s = std::chrono::duration<double>(Clock::now() - loop_start).count();
  }
  summary.passes_mean = summary.steps ? static_cast<double>(passes_total) / static_cast<double>(summary.steps) : 0.0;
  summary.projection_iterations_mean =
      summary.steps ? static_cast<double>(projections_total) / static_cast<double>(summary.steps) : 0.0;
  writer.flush();

  // ---- teardown: orderly on success, kill on failure ----
  for (auto* link : {&dyn, &con}) {
    if (failed) link->kill();
    else link->shutdown();
  }
  summary.messages = 0;
  summary.bytes = 0;
  for (auto* link : {&dyn, &con}) {
    summary.messages += link->stats().messages;
    summary.bytes += link->stats().bytes;
  }
  summary.messages += pass_link_messages;
  summary.bytes += pass_link_bytes;
  dyn.close_socket();
  con.close_socket();
  ctx.shutdown();
  dyn.join();
  con.join();

  if (options.plot && summary.steps > 0) {
    summary.plot = plot_violation(out_dir, summary.scene + " - " + summary.method + " (h = " + fmt(h) + " s, eps = " +
                                               fmt(settings.eps) + ")", writer.max_abs_phi_column());
  } else {
    summary.plot = "skipped";
  }
  write_summary(out_dir + "/summary.json", summary);
  return summary;
}

}  // namespace stagger::coordinator
