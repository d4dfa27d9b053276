// Internal: the two modules of a run: launched (processes over ipc or tcp, threads over inproc,
// calls over direct) or connected to, the handshake (Hello, Init, Restore) and the teardown.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <zmq.hpp>

#include "coordinator/run.hpp"
#include "module_link.hpp"
#include "stagger/shm.hpp"
#include "stagger_core/subsystems.hpp"
#include "scene_io/scene.hpp"
#include "stagger_proto/messages.pb.h"

namespace stagger::coordinator {

// Removes the private ipc directory at the end of the run.
struct TempDir {
  std::string path;
  TempDir() = default;
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  ~TempDir();
};

// Transport shm: the run's segments (docs/protocol.md, "Shared memory"). Their names are unlinked
// once both modules mapped them, and at the latest when this goes.
struct SharedMemory {
  std::string dyn_name, con_name;  // "stagger-<pid>-<random>-<role>"
  std::uint64_t token = 0;
  std::shared_ptr<wire::shm::Segment> dyn, con;
  // A scene split into subsystems: the segments of the dynamics modules of subsystems 2..K.
  std::vector<std::string> more_dyn_names;
  std::vector<std::shared_ptr<wire::shm::Segment>> more_dyn;
  SharedMemory() = default;
  SharedMemory(const SharedMemory&) = delete;
  SharedMemory& operator=(const SharedMemory&) = delete;
  ~SharedMemory() { unlink(); }
  void unlink() {
    wire::shm::Segment::unlink(dyn_name);
    wire::shm::Segment::unlink(con_name);
    for (const std::string& name : more_dyn_names) wire::shm::Segment::unlink(name);
  }
};

/// One dynamics module's part of a scene split into subsystems (docs/scaling.md "Subsystems").
struct SubsystemPart {
  std::string name;                   // "": the whole scene (not split)
  scene_model::SubsystemIndex index;  // where its q and v sit in the whole scene's
  int n = 0, nq = 0;                  // its velocities and coordinates
};

/// The scene's subsystems with RunOptions::subsystems `even` (stagger_core/subsystems.hpp): one part
/// named "" when the scene is not split. Builds each part's model, so that an error (an event, say) is
/// refused (Error(bad_scene), naming the scene's file and line) before any module starts; `interface`
/// becomes the model of the forces between subsystems (null: none).
std::vector<SubsystemPart> plan_subsystems(const scene_model::LoadedScene& loaded, const scene_model::Model& whole, int even,
                                           std::shared_ptr<const scene_model::Model>& interface);

struct ModuleSet {
  zmq::context_t ctx{1};
  ModuleLink dyn{"dynamics"}, con{"constraint"};
  // A scene split into K subsystems: the parts (one, named "", when not split), Hello.subsystems, and
  // the dynamics modules of parts 1..K-1 (dyn is part 0's).
  std::vector<SubsystemPart> parts;
  std::shared_ptr<const scene_model::Model> interface;  // the forces between subsystems (null: none)
  std::uint32_t even = 0;
  std::vector<std::unique_ptr<ModuleLink>> more_dyn;
  bool split() const { return parts.size() > 1; }
  /// Every dynamics module, part by part.
  std::vector<ModuleLink*> dynamics() {
    std::vector<ModuleLink*> out{&dyn};
    for (auto& link : more_dyn) out.push_back(link.get());
    return out;
  }
  /// Every module: the dynamics modules, then the constraint module.
  std::vector<ModuleLink*> all() {
    std::vector<ModuleLink*> out = dynamics();
    out.push_back(&con);
    return out;
  }
  TempDir ipc_dir;
  SharedMemory shm;           // transport shm only
  std::string peer_endpoint;  // where the dynamics module binds the pass link ("" none)
};

/// Launches the modules or connects to them, as `options` say; with `pass_link`, chooses the pass
/// link's endpoint (cleared when there is no place for one). A tcp launch fills `curve` with the run's
/// own keys. Throws stagger::Error.
void start_modules(const RunOptions& options, CurveSetup& curve, const std::string& scene_path, bool& pass_link,
                   ModuleSet& modules);

/// What the handshake tells the modules.
struct HandshakeData {
  std::uint64_t digest = 0;
  int n = 0, m = 0;
  int nq = 0;  // the size of q (n but for the quaternions of a spatial scene)
  int all_rows = 0;  // every row an event may switch on (the size of the largest message)
  double h = 0.0, t0 = 0.0;
  const Settings* settings = nullptr;
  std::chrono::milliseconds timeout{0};
  const CurveSetup* curve = nullptr;
  Eigen::VectorXd q, v, a, lambda;          // the initial state (Init)
  const wire::Checkpoint* checkpoint = nullptr;  // Restore from it, if not null
  double model_setup_s = 0.0;  // the coordinator's own set-up of the model, for the hint of a timeout
};

/// Hello, Init and (resuming) Restore with each module. Returns whether the pass link is agreed:
/// `pass_link` and both modules offer it. Throws Error(handshake) naming the first mismatch.
bool handshake(ModuleSet& modules, const HandshakeData& data, bool pass_link);

/// Orderly end (Shutdown, then wait) or, after a failure, kill; then closes the sockets and joins
/// the threads. Returns the messages and bytes the coordinator exchanged.
wire::ChannelStats stop_modules(ModuleSet& modules, bool failed);

}  // namespace stagger::coordinator
