#include "modules.hpp"

#include <signal.h>
#include <stdlib.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstdio>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>

#include "stagger_core/error.hpp"
#include "stagger/security.hpp"
#include "stagger/solver_config.hpp"
#include "stagger/vectors.hpp"

namespace stagger::coordinator {

TempDir::~TempDir() {
  if (!path.empty()) {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
}

namespace {

namespace fs = std::filesystem;

// Whether `name` is one mkdtemp("/tmp/stagger-XXXXXX") makes: "stagger-" and six letters or digits.
bool run_dir_name(const std::string& name) {
  constexpr std::size_t kPrefix = 8;  // "stagger-"
  if (name.size() != kPrefix + 6 || name.rfind("stagger-", 0) != 0) return false;
  return std::all_of(name.begin() + kPrefix, name.end(), [](char c) { return std::isalnum(static_cast<unsigned char>(c)); });
}

// The private ipc folders of runs whose coordinator is gone (SIGKILL leaves them): /tmp/stagger-XXXXXX
// of this user with an `owner` file naming a pid that no longer exists. Only mkdtemp's names are
// opened: other /tmp/stagger-* folders (a test suite's outputs, thousands of them after some runs)
// made every start read each one (19,000 here: 0.1 s per run).
void remove_stale_run_dirs() {
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator("/tmp", ec)) {
    const std::string name = entry.path().filename().string();
    if (!run_dir_name(name) || !entry.is_directory(ec)) continue;
    std::ifstream owner(entry.path() / "owner");
    long long pid = 0;
    if (!(owner >> pid) || pid <= 0) continue;  // not a run folder of this kind: leave it
    if (::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;  // alive, or not ours to know
    fs::remove_all(entry.path(), ec);
  }
}

// A tcp launch: the module's key pair for this run in DIR/ROLE.key (mode 0600, in the 0700 run folder),
// the coordinator's public key in DIR/coordinator.pub; curve becomes the coordinator's client of it
// (a key pair of its own for the run, the module's public key). Returns the module's arguments.
std::vector<std::string> run_keys(const std::string& dir, const std::string& role, const wire::CurveKeyPair& coordinator,
                                  std::optional<wire::CurveClient>& curve) {
  const wire::CurveKeyPair module = wire::make_key_pair();
  wire::write_key_files(dir + "/" + role, module);
  curve = wire::CurveClient{coordinator, module.public_key};
  return {"--curve-key", dir + "/" + role + ".key", "--curve-clients", dir + "/coordinator.pub"};
}

// Hello.client: who holds a module's session, for the refusal a second coordinator gets.
std::string client_name() {
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) != 0) host[0] = '\0';
  return "coordinator pid " + std::to_string(::getpid()) + (host[0] ? std::string(" on ") + host : std::string());
}

// Hello: a module loads the scene and builds its model before it answers, so a timeout here says
// what to raise and how long the coordinator's own set-up of the same model took.
wire::Reply hello_call(ModuleLink& link, wire::Request& request, const HandshakeData& d) {
  try {
    return link.call(request, wire::Reply::kHello, "Hello", -1, d.t0);
  } catch (const Error& e) {
    if (e.code() != ErrorCode::timeout) throw;
    char took[32];
    std::snprintf(took, sizeof took, "%.3g", d.model_setup_s);
    throw Error(ErrorCode::timeout, std::string(e.what()) + ": a module loads the scene and builds its model before it "
                                    "answers Hello (the coordinator's own set-up of this model took " + took +
                                    " s); for a large scene raise --timeout-ms");
  }
}

// Transport shm: the names and token of the run's segments (created in the handshake, when their
// size is known); the segments of coordinators that are gone are removed first.
void name_segments(SharedMemory& shm, std::size_t dynamics_modules) {
  wire::shm::Segment::remove_stale();
  shm.dyn_name = wire::shm::new_segment_name("dynamics");
  shm.con_name = wire::shm::new_segment_name("constraint");
  shm.more_dyn_names.clear();
  for (std::size_t i = 1; i < dynamics_modules; ++i) {
    shm.more_dyn_names.push_back(wire::shm::new_segment_name("dynamics-" + std::to_string(i + 1)));
  }
  shm.token = wire::shm::random_token();
}

// The endpoint and key-file suffix of subsystem i's dynamics module: "" for the first, "-2", "-3", ...
std::string part_suffix(std::size_t i) { return i == 0 ? "" : "-" + std::to_string(i + 1); }

void launch(const RunOptions& options, CurveSetup& curve, const std::string& scene_path, ModuleSet& s) {
  ModuleLink& con = s.con;
  if (!options.dynamics_endpoint.empty() || !options.constraint_endpoint.empty()) {
    if (options.dynamics_endpoint.empty() || options.constraint_endpoint.empty()) {
      throw Error(ErrorCode::bad_scene, "--dynamics-endpoint and --constraint-endpoint go together");
    }
    // A scene split into K subsystems: K endpoints, subsystem by subsystem (each module may be on a host of its own).
    const std::vector<std::string> endpoints = endpoint_list(options.dynamics_endpoint);
    const std::vector<ModuleLink*> dynamics = s.dynamics();
    if (endpoints.size() != dynamics.size()) {  // Run::plan_split names the mistake before this
      throw Error(ErrorCode::bad_scene, "--dynamics-endpoint: not one endpoint per dynamics module");
    }
    for (std::size_t i = 0; i < dynamics.size(); ++i) {
      dynamics[i]->open(s.ctx, endpoints[i], false, options.timeout, i == 0 ? curve.dynamics : curve.more_dynamics[i - 1]);
    }
    con.open(s.ctx, options.constraint_endpoint, false, options.timeout, curve.constraint);
    if (options.transport == "shm") name_segments(s.shm, s.parts.size());  // modules of this host: shm_open fails elsewhere
  } else if (options.transport == "direct") {
    if (!options.direct_dynamics || !options.direct_constraint) {
      throw Error(ErrorCode::bad_scene, "transport direct is not available in this program");
    }
    for (ModuleLink* link : s.dynamics()) link->open_direct(options.direct_dynamics(scene_path));
    con.open_direct(options.direct_constraint(scene_path));
  } else if (options.transport == "inproc") {
    if (!options.inproc_dynamics || !options.inproc_constraint) {
      throw Error(ErrorCode::bad_scene, "transport inproc is not available in this program");
    }
    static std::atomic<int> counter{0};
    const std::string id = std::to_string(::getpid()) + "-" + std::to_string(counter++);
    const std::vector<ModuleLink*> dynamics = s.dynamics();
    for (std::size_t i = 0; i < dynamics.size(); ++i) {
      dynamics[i]->open(s.ctx, "inproc://stagger-dynamics-" + id + part_suffix(i), true, options.timeout);
    }
    con.open(s.ctx, "inproc://stagger-constraint-" + id, true, options.timeout);
    for (ModuleLink* link : dynamics) link->launch_thread(options.inproc_dynamics, s.ctx, link->endpoint(), scene_path);
    con.launch_thread(options.inproc_constraint, s.ctx, con.endpoint(), scene_path);
  } else if (options.transport == "ipc" || options.transport == "shm" || options.transport == "tcp") {
    remove_stale_run_dirs();
    if (options.transport == "shm") name_segments(s.shm, s.parts.size());
    char tmpl[] = "/tmp/stagger-XXXXXX";  // mkdtemp: mode 0700, private to this user
    if (!::mkdtemp(tmpl)) throw Error(ErrorCode::io, "cannot create a private run directory in /tmp");
    s.ipc_dir.path = tmpl;
    std::ofstream(s.ipc_dir.path + "/owner") << ::getpid() << "\n";  // for remove_stale_run_dirs
    const std::vector<ModuleLink*> dynamics = s.dynamics();
    curve.more_dynamics.assign(dynamics.size() - 1, std::nullopt);
    const auto dyn_curve = [&](std::size_t i) -> std::optional<wire::CurveClient>& {
      return i == 0 ? curve.dynamics : curve.more_dynamics[i - 1];
    };
    std::vector<std::string> dyn_eps(dynamics.size(), "tcp://127.0.0.1:*");
    std::string con_ep = "tcp://127.0.0.1:*";
    std::vector<std::vector<std::string>> dyn_keys(dynamics.size());
    std::vector<std::string> con_keys;
    if (options.transport != "tcp") {  // shm: its handshake over ipc
      for (std::size_t i = 0; i < dynamics.size(); ++i) dyn_eps[i] = "ipc://" + s.ipc_dir.path + "/dynamics" + part_suffix(i);
      con_ep = "ipc://" + s.ipc_dir.path + "/constraint";
    } else {
      // Loopback tcp is open to every local process: per-run CURVE keys, handed over in the private folder.
      const wire::CurveKeyPair coordinator = wire::make_key_pair();
      std::ofstream(s.ipc_dir.path + "/coordinator.pub") << "public-key = \"" << coordinator.public_key << "\"\n";
      for (std::size_t i = 0; i < dynamics.size(); ++i) {
        dyn_keys[i] = run_keys(s.ipc_dir.path, "dynamics" + part_suffix(i), coordinator, dyn_curve(i));
      }
      con_keys = run_keys(s.ipc_dir.path, "constraint", coordinator, curve.constraint);
    }
    for (std::size_t i = 0; i < dynamics.size(); ++i) dynamics[i]->open(s.ctx, dyn_eps[i], true, options.timeout, dyn_curve(i));
    con.open(s.ctx, con_ep, true, options.timeout, curve.constraint);
    const std::string dir = options.module_dir.empty() ? self_dir() : options.module_dir;
    for (std::size_t i = 0; i < dynamics.size(); ++i) {
      dynamics[i]->launch_process(options.dynamics_exe.empty() ? dir + "/dynamics_module" : options.dynamics_exe,
                                  dynamics[i]->endpoint(), scene_path, dyn_keys[i]);
    }
    con.launch_process(options.constraint_exe.empty() ? dir + "/constraint_module" : options.constraint_exe, con.endpoint(),
                       scene_path, con_keys);
  } else {
    throw Error(ErrorCode::bad_scene, "--transport: '" + options.transport + "' is not one of ipc, shm, tcp, inproc, direct");
  }
}

}  // namespace

std::vector<SubsystemPart> plan_subsystems(const scene_model::LoadedScene& loaded, const scene_model::Model& whole, int even,
                                           std::shared_ptr<const scene_model::Model>& interface) {
  std::vector<SubsystemPart> parts;
  interface.reset();
  try {
    const scene_model::Partition p = scene_model::partition(loaded.description(), even);
    if (!p.split()) return {SubsystemPart{}};
    scene_model::SceneDescription between = scene_model::interface_scene(loaded.description(), p);
    if (!between.forces.empty()) interface = std::make_shared<const scene_model::Model>(between);
    for (std::size_t i = 0; i < p.names.size(); ++i) {
      const scene_model::Model model(scene_model::subsystem_scene(loaded.description(), p, static_cast<int>(i)));
      parts.push_back(SubsystemPart{p.names[i], scene_model::subsystem_index(whole, model), model.n(), model.nq()});
    }
  } catch (const scene_model::SceneError& e) {
    throw Error(ErrorCode::bad_scene, loaded.where(e.path()) + ": " + e.what());
  }
  return parts;
}

void start_modules(const RunOptions& options, CurveSetup& curve, const std::string& scene_path, bool& pass_link,
                   ModuleSet& s) {
  if (s.split()) {
    s.dyn.set_label("subsystem '" + s.parts[0].name + "'");
    for (std::size_t i = 1; i < s.parts.size(); ++i) {
      s.more_dyn.push_back(std::make_unique<ModuleLink>("dynamics", "subsystem '" + s.parts[i].name + "'"));
    }
  }
  launch(options, curve, scene_path, s);
  // The pass link: the dynamics module binds it, the constraint module connects to it.
  if (pass_link) {
    if (options.transport == "shm") s.peer_endpoint = wire::kShmScheme + s.shm.dyn_name;  // launched or connected
    else if (!options.dynamics_endpoint.empty()) s.peer_endpoint = pass_endpoint_beside(options.dynamics_endpoint);
    else if (options.transport == "ipc") s.peer_endpoint = "ipc://" + s.ipc_dir.path + "/pass";
    else if (options.transport == "tcp") s.peer_endpoint = "tcp://127.0.0.1:*";
    else s.peer_endpoint = "inproc://" + s.dyn.endpoint().substr(std::string("inproc://").size()) + "-pass";
    if (s.peer_endpoint.empty()) pass_link = false;
    s.con.watch_also(s.dyn);
  }
}

namespace {

// The ring of the constraint module's replies to the coordinator: how many StepDone of a batch may
// wait for the coordinator (which sleeps, and is woken once half of them are there) before the
// constraint module waits for it. As many as fit in 8 MB, 16 to 256: each wake of the coordinator
// takes a core from a module for a while (on two cores), so the fewer the better; docs/performance.md.
int step_ring(std::size_t capacity) {
  constexpr std::size_t kRingBytes = std::size_t{8} << 20;
  return static_cast<int>(std::clamp<std::size_t>(kRingBytes / (capacity + 64), 16, 256));
}

// Transport shm: the two segments of the run, before the Hellos that name them.
void create_segments(SharedMemory& shm, const HandshakeData& d) {
  const std::size_t capacity = static_cast<std::size_t>(wire::max_message_bytes(d.nq, d.all_rows));
  shm.dyn = std::make_shared<wire::shm::Segment>(wire::shm::Segment::create(shm.dyn_name, 2, capacity, shm.token));
  shm.con = std::make_shared<wire::shm::Segment>(wire::shm::Segment::create(shm.con_name, 1, capacity, shm.token, step_ring(capacity)));
  shm.more_dyn.clear();
  for (const std::string& name : shm.more_dyn_names) {  // no pass link in a split run: one link each
    shm.more_dyn.push_back(std::make_shared<wire::shm::Segment>(wire::shm::Segment::create(name, 1, capacity, shm.token)));
  }
}

}  // namespace

bool handshake(ModuleSet& s, const HandshakeData& d, bool pass_link) {
  const Settings& settings = *d.settings;
  const bool shm = !s.shm.dyn_name.empty();
  if (shm) create_segments(s.shm, d);
  std::uint64_t dynamics_session = 0;  // for the constraint module's requests on the pass link
  const std::vector<ModuleLink*> links = s.all();
  for (std::size_t i = 0; i < links.size(); ++i) {
    ModuleLink* link = links[i];
    const bool dynamics = link != &s.con;
    // A subsystem's dynamics module: its own n, no rows, its part of the initial state.
    const SubsystemPart* part = dynamics && s.split() ? &s.parts[i] : nullptr;
    const int n = part ? part->n : d.n, m = part ? 0 : d.m;
    wire::Request request;
    wire::Hello* hello = request.mutable_hello();
    hello->set_protocol_version(wire::kProtocolVersion);
    hello->set_expected_role(dynamics ? "dynamics" : "constraint");
    hello->set_scene_digest(d.digest);
    hello->set_n(n);
    hello->set_m(m);
    if (part) {
      hello->set_subsystem(part->name);
      hello->set_subsystems(s.even);
    }
    hello->set_h(d.h);
    hello->set_t0(d.t0);
    wire::put(static_cast<const core::SolverConfig&>(settings), hello->mutable_solver());
    if (!s.peer_endpoint.empty()) {
      hello->set_peer_endpoint(s.peer_endpoint);
      hello->set_peer_timeout_ms(static_cast<std::uint32_t>(d.timeout.count()));
      // With CURVE the pass link is CURVE too: the dynamics module admits the constraint
      // module's key, which connects with its own key pair to the dynamics module's.
      if (d.curve->dynamics && dynamics) hello->set_peer_client_key(d.curve->constraint->server_public_key);
      if (d.curve->dynamics && !dynamics) hello->set_peer_server_key(d.curve->dynamics->server_public_key);
    }
    hello->set_client(client_name());
    // A module this coordinator can no longer reach (killed, its host gone) takes a new session after three
    // of its receive timeouts without a request (the longest silence of a live coordinator is one: a Hello).
    hello->set_session_timeout_ms(static_cast<std::uint32_t>(std::max<std::int64_t>(3 * d.timeout.count(), 1000)));
    if (!dynamics) hello->set_peer_session(dynamics_session);
    if (shm) {
      hello->set_shm_segment(!dynamics ? s.shm.con_name : i == 0 ? s.shm.dyn_name : s.shm.more_dyn_names[i - 1]);
      hello->set_shm_token(s.shm.token);
    }
    const wire::Reply reply = hello_call(*link, request, d);
    const wire::HelloReply& r = reply.hello();
    if (shm && !r.shm()) {
      throw Error(ErrorCode::handshake, link->describe() + ": does not serve shared memory (HelloReply.shm is false): "
                                                            "use --transport ipc with a module of one's own");
    }
    if (shm) link->attach_shm(!dynamics ? s.shm.con : i == 0 ? s.shm.dyn : s.shm.more_dyn[i - 1], 0);
    link->set_session(r.session());  // every later request of this run carries it
    if (dynamics) dynamics_session = r.session();
    if (dynamics && !s.peer_endpoint.empty()) {
      // A dynamics module that does not offer the pass link: every pass goes through here.
      s.peer_endpoint = r.peer_endpoint();  // with the OS-chosen port
      if (s.peer_endpoint.empty()) pass_link = false;
    }
    // A constraint module of the user's own that does not speak Step: the same.
    if (!dynamics && !r.pass_link()) pass_link = false;
    if (r.scene_digest() != d.digest) {
      throw Error(ErrorCode::handshake, link->describe() + ": scene digest differs: the module loaded a scene with digest " +
                                            wire::hex_digest(r.scene_digest()) + ", the coordinator's is " +
                                            wire::hex_digest(d.digest));
    }
    if (r.protocol_version() != wire::kProtocolVersion || r.role() != hello->expected_role() || r.n() != n ||
        r.m() != m) {
      throw Error(ErrorCode::handshake, link->describe() + ": HelloReply does not match (role '" + r.role() +
                                            "', protocol " + std::to_string(r.protocol_version()) + ", n " +
                                            std::to_string(r.n()) + ", m " + std::to_string(r.m()) + ")");
    }
    if (shm && !dynamics) s.shm.unlink();  // both modules mapped both segments
    if (part) {
      send_init(*link, scene_model::gather(d.q, part->index.q), scene_model::gather(d.v, part->index.v),
                scene_model::gather(d.a, part->index.v),
                Eigen::VectorXd(), 0, d.t0);
    } else {
      send_init(*link, d.q, d.v, d.a, d.lambda, 0, d.t0);
    }
    if (d.checkpoint) {
      wire::Request restore;
      if (part && i > 0 && static_cast<int>(i) - 1 >= d.checkpoint->more_dynamics_size()) {
        throw Error(ErrorCode::bad_scene, "checkpoint.pb holds " + std::to_string(d.checkpoint->more_dynamics_size() + 1) +
                                              " dynamics states, the run has " + std::to_string(s.parts.size()) + " subsystems");
      }
      *restore.mutable_restore()->mutable_state() = !dynamics ? d.checkpoint->constraint()
                                                    : i == 0 ? d.checkpoint->dynamics()
                                                             : d.checkpoint->more_dynamics(static_cast<int>(i) - 1);
      link->call(restore, wire::Reply::kAck, "Restore", d.checkpoint->step(), d.t0);
    }
  }
  return pass_link;
}

wire::ChannelStats stop_modules(ModuleSet& s, bool failed) {
  const std::vector<ModuleLink*> links = s.all();
  for (ModuleLink* link : links) {
    if (failed) link->kill();
    else link->shutdown();
  }
  wire::ChannelStats stats;
  for (ModuleLink* link : links) {
    stats.messages += link->stats().messages;
    stats.bytes += link->stats().bytes;
  }
  for (ModuleLink* link : links) link->close_socket();
  s.ctx.shutdown();
  for (ModuleLink* link : links) link->join();
  return stats;
}

}  // namespace stagger::coordinator
