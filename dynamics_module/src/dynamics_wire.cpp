// The transport edge of the dynamics module: Request -> Integrator -> Reply.
#include <algorithm>
#include <cstdio>
#include <memory>
#include <optional>

#include "stagger_core/integrator.hpp"
#include "dynamics_module/server.hpp"
#include "stagger_core/events.hpp"
#include "stagger_core/model.hpp"
#include "stagger_core/subsystems.hpp"
#include "scene_io/scene.hpp"
#include "stagger/module_session.hpp"
#include "stagger/points.hpp"
#include "stagger/channel.hpp"
#include "stagger_core/error.hpp"
#include "stagger/fault.hpp"
#include "stagger/vectors.hpp"

namespace stagger::dynamics {

namespace {

class Session {
 public:
  Session(const std::string& scene_path, zmq::context_t* ctx, std::shared_ptr<wire::ModuleSecurity> security)
      : Session(scene_model::load_scene_file(scene_path), ctx, std::move(security)) {}
  Session(const scene_model::LoadedScene& loaded, zmq::context_t* ctx, std::shared_ptr<wire::ModuleSecurity> security)
      : description_(loaded.description()), model_(description_), events_(description_, model_),
        digest_(scene_model::scene_digest(loaded.scene)), ctx_(ctx), security_(std::move(security)) {}

  /// The pass-link socket once the handshake bound it (served by the same loop), else null.
  zmq::socket_t* peer() { return peer_ ? &*peer_ : nullptr; }
  /// The shared-memory segment once a Hello opened one (transport shm), else null.
  wire::shm::Segment* segment() { return segment_.get(); }

  wire::Reply handle(const wire::Request& request) {
    wire::Reply reply;
    handle_into(request, reply);
    return reply;
  }

  /// The largest request this scene can need (wire::max_message_bytes): larger frames are refused
  /// by the socket before they are buffered.
  std::int64_t max_message_bytes() const {
    return wire::max_message_bytes(model_.nq(), static_cast<int>(model_.all_row_names().size()));
  }

  /// Answers `request` in `reply`, which may hold an earlier answer: each body is emptied before it
  /// is written (wire::fresh), so a reply of the same type keeps its storage (transport direct).
  void handle_into(const wire::Request& request, wire::Reply& reply) {
    const int n = model_.n();
    if (request.body_case() != wire::Request::kApply) speculation_.reset();  // only the next Apply may adopt it
    switch (request.body_case()) {
      case wire::Request::kHello:
        select_subsystem(request.hello());  // n and m are then the subsystem's
        *reply.mutable_hello() = wire::answer_hello(request.hello(), "dynamics", digest_, model_.n(), model_.m());
        integrator_ = std::make_unique<Integrator>(model_, request.hello().h(), request.hello().t0());
        segment_.reset();
        if (!request.hello().shm_segment().empty()) {
          segment_ = wire::open_module_segment(request.hello().shm_segment(), request.hello().shm_token(), "dynamics");
          reply.mutable_hello()->set_shm(true);
        }
        if (request.hello().peer_endpoint().rfind(wire::kShmScheme, 0) == 0) {
          // The pass link on link 1 of this module's own segment: nothing to bind.
          const std::string& peer = request.hello().peer_endpoint();
          if (!segment_ || peer.substr(wire::kShmScheme.size()) != segment_->name() || segment_->links() < 2) {
            throw Error(ErrorCode::handshake, "dynamics module: Hello.peer_endpoint " + peer +
                                                  " is not link 1 of this module's segment (Hello.shm_segment)");
          }
          peer_.reset();
          reply.mutable_hello()->set_peer_endpoint(peer);
        } else if (!request.hello().peer_endpoint().empty()) {
          if (!ctx_) throw Error(ErrorCode::handshake, "dynamics module: Hello.peer_endpoint needs a socket transport");
          const std::string& client_key = request.hello().peer_client_key();
          if (!client_key.empty()) {
            if (!security_) {
              throw Error(ErrorCode::handshake, "dynamics module: Hello.peer_client_key: this module has no CURVE key (--curve-key)");
            }
            security_->authenticator->admit(client_key, wire::kPassLinkDomain);
          }
          peer_.reset();  // a second Hello: the old socket goes before the new one binds its path
          try {
            peer_ = wire::open_server_socket(*ctx_, request.hello().peer_endpoint(), true,
                                             client_key.empty() ? nullptr : security_.get(), wire::kPassLinkDomain,
                                             max_message_bytes());
            reply.mutable_hello()->set_peer_endpoint(peer_->get(zmq::sockopt::last_endpoint));
          } catch (const zmq::error_t& e) {
            // Not an address of this machine (a host name, a NAT): no pass link, and an empty
            // HelloReply.peer_endpoint tells the coordinator to carry the passes itself.
            peer_.reset();
            std::fprintf(stderr, "dynamics module: no pass link: cannot bind %s (%s)\n",
                         request.hello().peer_endpoint().c_str(), e.what());
          }
        }
        return;
      case wire::Request::kInit: {
        auto& integrator = require_integrator("Init");
        const Eigen::VectorXd q = wire::get(request.init().q(), model_.nq(), "Init.q");
        const Eigen::VectorXd v = wire::get(request.init().v(), n, "Init.v");
        const Eigen::VectorXd a = wire::get(request.init().a(), n, "Init.a");
        if (request.init().step() > 0) {  // a restart as step k, with the events fired by then if given (checked first)
          if (request.init().events_fired_size() > 0) restore_events(request.init().events_fired(), "Init.events_fired");
          integrator.restore(request.init().step(), q, v, a);
        } else {
          integrator.init(q, v, a);
        }
        reply.mutable_ack();
        return;
      }
      case wire::Request::kPredict: {
        auto& integrator = require_integrator("Predict");
        const wire::Predict& p = request.predict();
        if (p.commit_previous()) {
          const Eigen::VectorXd dq = wire::get_or_zero(p.dq(), n, "Predict.dq");
          const Eigen::VectorXd dv = wire::get_or_zero(p.dv(), n, "Predict.dv");
          commit(integrator, dq, dv, p.f().empty() ? Eigen::VectorXd() : wire::get(p.f(), n, "Predict.f"), p.fired());
        }
        // Predict.h: this step's size (variable steps); 0: the Hello's h, with t = t0 + step h.
        wire::put(p.h() == 0.0 ? integrator.predict(p.step(), p.predictor())
                               : integrator.predict(p.step(), p.t(), p.h(), p.predictor()),
                  wire::fresh(reply.mutable_point()), p.omit());
        return;
      }
      case wire::Request::kEvaluate: {
        auto& integrator = require_integrator("Evaluate");
        const Eigen::VectorXd q = wire::get(request.evaluate().q(), model_.nq(), "Evaluate.q");
        const Eigen::VectorXd v = wire::get(request.evaluate().v(), n, "Evaluate.v");
        wire::put(integrator.evaluate(q, v), wire::fresh(reply.mutable_point()));
        return;
      }
      case wire::Request::kApply:
        answer_apply(request.apply(), wire::fresh(reply.mutable_point()));
        return;
      case wire::Request::kCommit: {
        auto& integrator = require_integrator("Commit");
        const wire::Commit& c = request.commit();
        const Eigen::VectorXd dq = wire::get_or_zero(c.dq(), n, "Commit.dq");
        const Eigen::VectorXd dv = wire::get_or_zero(c.dv(), n, "Commit.dv");
        commit(integrator, dq, dv, c.f().empty() ? Eigen::VectorXd() : wire::get(c.f(), n, "Commit.f"), c.fired());
        reply.mutable_ack();
        return;
      }
      case wire::Request::kSnapshot: {
        auto& integrator = require_integrator("Snapshot");
        if (integrator.pending()) throw Error(ErrorCode::bad_message, "Snapshot with a step in progress: Commit first");
        wire::ModuleState* state = wire::fresh(reply.mutable_state());
        state->set_role("dynamics");
        state->set_step(integrator.committed_step());
        for (const Eigen::VectorXd* x : {&integrator.q(), &integrator.v(), &integrator.a()}) {
          for (double value : *x) state->add_values(value);
        }
        // A subsystem's module: the scene's events it was told of (it decides none itself).
        for (bool fired : subsystem_.empty() ? events_.fired() : fired_) state->add_events_fired(fired);
        return;
      }
      case wire::Request::kRestore: {
        auto& integrator = require_integrator("Restore");
        const wire::ModuleState& state = request.restore().state();
        const int nq = model_.nq();
        if (state.role() != "dynamics" || state.values_size() != nq + 2 * n) {
          throw Error(ErrorCode::bad_message, "Restore.state is not a dynamics state of " + std::to_string(nq + 2 * n) + " values");
        }
        const double* x = state.values().data();
        integrator.restore(state.step(), Eigen::Map<const Eigen::VectorXd>(x, nq), Eigen::Map<const Eigen::VectorXd>(x + nq, n),
                           Eigen::Map<const Eigen::VectorXd>(x + nq + n, n));
        restore_events(state.events_fired(), "Restore.state.events_fired");
        reply.mutable_ack();
        return;
      }
      case wire::Request::kShutdown:
        reply.mutable_ack();
        return;
      default:
        throw Error(ErrorCode::bad_message, "dynamics module: unexpected request type (field " +
                                                std::to_string(static_cast<int>(request.body_case())) + ")");
    }
  }

 private:
  // Hello.subsystem and .subsystems (docs/scaling.md "Subsystems"): from now on this module integrates
  // that subsystem's bodies alone (its own scene: stagger_core/subsystems.hpp), or the whole scene.
  void select_subsystem(const wire::Hello& hello) {
    if (hello.subsystem() == subsystem_ && hello.subsystems() == subsystems_) return;
    integrator_.reset();  // it refers to model_
    const int even = static_cast<int>(hello.subsystems());
    try {
      if (hello.subsystem().empty()) {
        part_ = description_;
      } else {
        const scene_model::Partition p = scene_model::partition(description_, even);
        const auto it = std::find(p.names.begin(), p.names.end(), hello.subsystem());
        if (it == p.names.end()) {
          std::string names;
          for (const std::string& name : p.names) names += (names.empty() ? "'" : ", '") + name + "'";
          throw Error(ErrorCode::handshake, "dynamics module: Hello.subsystem '" + hello.subsystem() +
                                                "' is not a subsystem of this scene (with Hello.subsystems " +
                                                std::to_string(even) + " its subsystems are " + names + ")");
        }
        part_ = scene_model::subsystem_scene(description_, p, static_cast<int>(it - p.names.begin()));
      }
      model_ = scene_model::Model(part_);
      events_ = scene_model::EventMonitor(part_, model_);
    } catch (const scene_model::SceneError& e) {
      throw Error(ErrorCode::handshake, std::string("dynamics module: Hello.subsystem '") + hello.subsystem() + "': " + e.what());
    }
    subsystem_ = hello.subsystem();
    subsystems_ = hello.subsystems();
    fired_.assign(description_.events.size(), false);
  }

  // Commits, then applies the scene's events at the committed q: the forces they add or remove
  // are this module's part (the constraint rows are the constraint module's). A subsystem's module
  // applies the events the coordinator names (`fired`) instead: it sees its own bodies' q only.
  void commit(Integrator& integrator, const Eigen::VectorXd& dq, const Eigen::VectorXd& dv, const Eigen::VectorXd& f,
              const google::protobuf::RepeatedPtrField<std::string>& fired) {
    if (!subsystem_.empty()) {
      integrator.commit(dq, dv, f);
      for (const std::string& name : fired) apply_event(name);
      return;
    }
    if (events_.empty()) {
      integrator.commit(dq, dv, f);
      return;
    }
    const Eigen::VectorXd q_prev = integrator.q();
    integrator.commit(dq, dv, f);
    (void)events_.update(q_prev, integrator.q(), model_);
  }

  // The forces as after the scene's events `fired` (Restore, and Init's restart), from the initial ones.
  void restore_events(const google::protobuf::RepeatedField<bool>& fired, const char* what) {
    if (fired.size() != static_cast<int>(description_.events.size())) {
      throw Error(ErrorCode::bad_message, std::string(what) + " has " + std::to_string(fired.size()) + " flags, the scene " +
                                              std::to_string(description_.events.size()) + " events");
    }
    model_.set_active(model_.initial_active());
    if (subsystem_.empty()) {
      events_.restore(std::vector<bool>(fired.begin(), fired.end()), model_);
      return;
    }
    fired_.assign(description_.events.size(), false);
    for (int i = 0; i < fired.size() && i < static_cast<int>(description_.events.size()); ++i) {
      if (fired.Get(i)) apply_event(scene_model::event_name(description_, static_cast<std::size_t>(i)));
    }
  }

  // A subsystem's module: the force changes of the scene's event `name` (those of its own forces).
  void apply_event(const std::string& name) {
    const int i = scene_model::find_event(description_, name);
    if (i < 0) {
      throw Error(ErrorCode::bad_message, "dynamics module: Predict.fired or Commit.fired names '" + name +
                                              "', not an event of the scene");
    }
    fired_.resize(description_.events.size(), false);
    fired_[static_cast<std::size_t>(i)] = true;
    scene_model::apply_event_forces(description_, static_cast<std::size_t>(i), model_);
  }

  Integrator& require_integrator(const char* what) {
    if (!integrator_) throw Error(ErrorCode::bad_message, std::string(what) + " before Hello");
    return *integrator_;
  }
  // Apply, with the pass link's speculative predictor (docs/protocol.md): `adopt` first takes the previous
  // Apply's speculation as the state (the step committed without corrections, the next one begun); with
  // `speculate`, the answer carries the next step's predicted point, computed on a copy (nothing changes
  // here until an Apply adopts it). Not with events: a commit may switch forces.
  void answer_apply(const wire::Apply& apply, wire::DynPoint* point) {
    require_integrator("Apply");
    if (apply.adopt() > 0) {
      if (!speculation_ || speculated_step_ != apply.adopt()) {
        throw Error(ErrorCode::bad_message, "Apply.adopt " + std::to_string(apply.adopt()) +
                                                ": the previous request was not an Apply speculating on that step");
      }
      integrator_ = std::make_unique<Integrator>(*speculation_);
    }
    speculation_.reset();
    wire::get_into(apply.f(), model_.n(), "Apply.f", f_);
    wire::put(integrator_->apply(f_), point, apply.omit());
    if (apply.has_speculate() && events_.empty()) {
      const wire::Speculate& next = apply.speculate();
      speculation_.emplace(*integrator_);
      speculated_step_ = next.step();
      speculation_->commit(Eigen::VectorXd(), Eigen::VectorXd(), Eigen::VectorXd());
      wire::put(next.h() == 0.0 ? speculation_->predict(next.step(), next.predictor())
                                : speculation_->predict(next.step(), next.t(), next.h(), next.predictor()),
                point->mutable_speculated(), apply.omit());
    }
  }


  scene_model::SceneDescription description_;  // the whole scene, as loaded
  scene_model::SceneDescription part_;         // the subsystem's (Hello.subsystem), or the whole
  std::string subsystem_;                      // Hello.subsystem ("": the whole scene)
  std::uint32_t subsystems_ = 0;               // Hello.subsystems
  std::vector<bool> fired_;                    // a subsystem's module: the scene's events it was told of
  scene_model::Model model_;  // the integrator holds a reference: replaced in place on an event
  scene_model::EventMonitor events_;
  std::uint64_t digest_;
  zmq::context_t* ctx_;
  std::shared_ptr<wire::ModuleSecurity> security_;
  std::optional<zmq::socket_t> peer_;
  std::shared_ptr<wire::shm::Segment> segment_;
  Eigen::VectorXd f_;  // Apply.f, its storage reused
  std::unique_ptr<Integrator> integrator_;
  std::optional<Integrator> speculation_;  // the last Apply's speculative next step (Apply.speculate)
  std::int64_t speculated_step_ = 0;
};

}  // namespace

wire::Handler make_handler(const std::string& scene_path) {
  return wire::make_session<Session>("dynamics", scene_path, nullptr).second;
}

wire::InPlaceHandler make_direct_handler(const std::string& scene_path) {
  return wire::make_direct_handler<Session>("dynamics", scene_path);
}

int run_server(zmq::context_t& ctx, const wire::ServeOptions& options) {
  return wire::serve_session<Session>("dynamics", ctx, options, [](Session& s) { return s.peer(); });
}

}  // namespace stagger::dynamics
