// The transport edge of the constraint module: Request -> Solver -> Reply.
#include <cmath>
#include <memory>
#include <optional>

#include "constraint_module/server.hpp"
#include "pass_link.hpp"
#include "scene_io/scene.hpp"
#include "stagger/channel.hpp"
#include "stagger/fault.hpp"
#include "stagger/module_session.hpp"
#include "stagger/points.hpp"
#include "stagger/solver_config.hpp"
#include "stagger/vectors.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/events.hpp"
#include "stagger_core/model.hpp"
#include "stagger_core/solver.hpp"
#include "stagger_core/stepper.hpp"

namespace stagger::constraint {

namespace {

class Session {
 public:
  Session(const std::string& scene_path, zmq::context_t* ctx, std::shared_ptr<wire::ModuleSecurity> security)
      : Session(scene_model::load_scene_file(scene_path), ctx, std::move(security)) {}
  Session(const scene_model::LoadedScene& loaded, zmq::context_t* ctx, std::shared_ptr<wire::ModuleSecurity> security)
      : model_(loaded.description()), events_(loaded.description(), model_), digest_(scene_model::scene_digest(loaded.scene)),
        ctx_(ctx), security_(std::move(security)) {}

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
    const int m = model_.m();
    if (ahead_.step >= 0 && answer_ahead(request, reply)) return;
    switch (request.body_case()) {
      case wire::Request::kHello: {
        const wire::Hello& hello = request.hello();
        *reply.mutable_hello() = wire::answer_hello(hello, "constraint", digest_, n, m);
        const core::SolverConfig config = wire::get(hello.solver());
        if (config.max_passes < 1) {
          throw Error(ErrorCode::handshake, "constraint module: Hello.solver.max_passes is " +
                                                std::to_string(config.max_passes) + ", expected >= 1");
        }
        if (config.predictor < 0 || config.predictor > 3) {
          throw Error(ErrorCode::handshake, "constraint module: Hello.solver.predictor is " +
                                                std::to_string(config.predictor) + ", expected 0..3");
        }
        if (!(config.tol >= 0.0)) {
          throw Error(ErrorCode::handshake, "constraint module: Hello.solver.tol must be >= 0");
        }
        const Settings settings = Settings::of(config, hello.h(), hello.t0());
        hello_h_ = h_ = hello.h();
        t0_ = hello.t0();
        restart_at_events_ = config.restart_at_events;
        try {
          solver_ = make_solver(model_, settings);
        } catch (const std::invalid_argument& e) {
          throw Error(ErrorCode::handshake, std::string("constraint module: Hello.solver: ") + e.what());
        }
        segment_.reset();
        if (!hello.shm_segment().empty()) {
          segment_ = wire::open_module_segment(hello.shm_segment(), hello.shm_token(), "constraint");
          reply.mutable_hello()->set_shm(true);
        }
        if (!hello.peer_endpoint().empty()) {
          open_pass_link(hello, n);
          stepper_ = std::make_unique<core::Stepper>(model_, *pass_link_, local_, core::StepperSettings::of(config, false));
          reply.mutable_hello()->set_pass_link(true);
        }
        // The last process of the run to map its segments: their names go now, so no crash of any
        // process can leave them in /dev/shm (the coordinator unlinks them too).
        if (segment_) wire::shm::Segment::unlink(segment_->name());
        if (peer_segment_) wire::shm::Segment::unlink(peer_segment_->name());
        return;
      }
      case wire::Request::kInit: {
        auto& solver = require_solver("Init");
        q_prev_ = wire::get(request.init().q(), model_.nq(), "Init.q");
        const Eigen::VectorXd v0 = wire::get(request.init().v(), n, "Init.v");
        if (request.init().step() > 0) {  // a restart as step k (local extrapolation), with the events fired by then
          const auto& fired = request.init().events_fired();
          if (fired.size() > 0) {
            const std::vector<int> before = model_.active_row_ids();
            set_fired(std::vector<bool>(fired.begin(), fired.end()), "Init.events_fired");
            if (model_.active_row_ids() != before) solver.remap(scene_model::row_map(before, model_.active_row_ids()), q_prev_, v0, request.init().t());
          }
          const Eigen::VectorXd lambda0 = wire::get(request.init().lambda(), model_.m(), "Init.lambda");
          solver.restart(lambda0, q_prev_, v0, request.init().t());
          committed_step_ = request.init().step();
        } else {
          solver.init(q_prev_, v0, wire::get(request.init().lambda(), m, "Init.lambda"));
        }
        reply.mutable_ack();
        return;
      }
      case wire::Request::kPass:
        answer_pass(request.pass(), wire::fresh(reply.mutable_force()));
        return;
      case wire::Request::kConCommit: {
        const wire::ConCommit& c = request.con_commit();
        const Eigen::VectorXd q_in = wire::get(c.q(), model_.nq(), "ConCommit.q");
        const Eigen::VectorXd v_in = wire::get(c.v(), n, "ConCommit.v");
        use_step(c.h());
        commit_at(c.step(), c.t(), q_in, v_in, commit_);
        put_commit(commit_, wire::fresh(reply.mutable_committed()));
        return;
      }
      case wire::Request::kStep: {
        const wire::Step& st = request.step();
        if (st.count() > 1 && wire::current_emitter()) {  // shm: the whole batch, a reply per step
          run_batch(st, reply);
          return;
        }
        run_step(st, wire::fresh(reply.mutable_step_done()));
        if (st.count() > 1) go_ahead(batch_step(st, st.step() + 1));  // sockets: the next, once this is sent
        return;
      }
      case wire::Request::kRollback:
        rollback(request.rollback().step());
        if (stepper_) stepper_->drop_pending();  // the pass link: that commit never reaches the dynamics module
        reply.mutable_ack();
        return;
      case wire::Request::kSnapshot: {
        auto& solver = require_solver("Snapshot");
        wire::ModuleState* state = wire::fresh(reply.mutable_state());
        state->set_role("constraint");
        state->set_step(committed_step_);
        std::vector<double> values;
        pack(values, q_prev_);
        const std::vector<double> own = solver.save();
        values.insert(values.end(), own.begin(), own.end());
        for (double value : values) state->add_values(value);
        for (bool fired : events_.fired()) state->add_events_fired(fired);
        return;
      }
      case wire::Request::kRestore: {
        auto& solver = require_solver("Restore");
        const wire::ModuleState& state = request.restore().state();
        if (state.role() != "constraint") throw Error(ErrorCode::bad_message, "Restore.state is not a constraint state");
        const std::vector<double> values(state.values().begin(), state.values().end());
        std::size_t at = 0;
        q_prev_ = unpack(values, at);
        set_fired(std::vector<bool>(state.events_fired().begin(), state.events_fired().end()), "Restore.state.events_fired");
        solver.restore(std::vector<double>(values.begin() + static_cast<std::ptrdiff_t>(at), values.end()));
        committed_step_ = state.step();
        reply.mutable_ack();
        return;
      }
      case wire::Request::kShutdown:
        reply.mutable_ack();
        return;
      default:
        throw Error(ErrorCode::bad_message, "constraint module: unexpected request type (field " +
                                                std::to_string(static_cast<int>(request.body_case())) + ")");
    }
  }

 private:
  void answer_pass(const wire::Pass& p, wire::ConForce* force) {
    use_step(p.h());
    const PassOutput out = pass_at(p.point(), p.step(), p.t(), "Pass.point");
    wire::put(out.lambda, force->mutable_lambda());
    wire::put(out.f, force->mutable_f());
    force->set_cond_s(out.cond_s);
  }

  PassOutput pass_at(const wire::DynPoint& pt, std::int64_t step, double t, const std::string& field) {
    auto& solver = require_solver("Pass");
    const int n = model_.n();
    PassInput& in = pass_input_;  // its storage reused from pass to pass
    in.step = step;
    in.t = t;
    wire::get_into(pt.q(), model_.nq(), field + ".q", in.q);
    wire::get_into(pt.v(), n, field + ".v", in.v);
    wire::get_into(pt.w(), n, field + ".w", in.w);
    wire::get_into(pt.hq(), model_.nq(), field + ".hq", in.hq);
    wire::get_into(pt.a_free(), n, field + ".a_free", in.a_free);
    return solver.pass(in);
  }

  // The commit of ConCommit and of the pass link's steps: corrections, then the events at the
  // committed state, computed as the coordinator and the dynamics module compute it.
  void commit_at(std::int64_t step, double t, const Eigen::VectorXd& q_in, const Eigen::VectorXd& v_in,
                 core::Commit& done) {
    auto& solver = require_solver("ConCommit");
    // The state before this commit, for a Rollback of it: a copy of the solver's few vectors, no message.
    before_.step = committed_step_;
    before_.q_prev = q_prev_;
    before_.solver = solver.save();
    before_.fired = events_.fired();
    before_.active = model_.active();
    before_.of_step = step;
    CommitOutput out = solver.commit(step, t, q_in, v_in);
    committed_step_ = step;
    Eigen::VectorXd q = q_in, v = v_in;
    if (out.dq.size() != 0) model_.integrate(q, out.dq, q);
    if (out.dv.size() != 0) v += out.dv;
    done.events.clear();
    if (!events_.empty()) {
      const std::vector<int> before = model_.active_row_ids();
      done.events = events_.update(q_prev_, q, model_);
      if (!done.events.empty()) solver.remap(scene_model::row_map(before, model_.active_row_ids()), q, v, t);
    }
    q_prev_ = q;
    done.dq = std::move(out.dq);
    done.dv = std::move(out.dv);
    done.f = std::move(out.f);
    done.projection_iterations = out.projection_iterations;
    if (restart_at_events_ && !done.events.empty() && model_.active() != before_.active) restart(q, v, t, done);
  }

  // The restart after an event that changed the rows (SolverConfig.restart_at_events, docs/method.md 5.12):
  // the plastic impact on the new rows (dv), the consistent a and lambda at (q, v + dv) with the new rows
  // and forces, and f such that the dynamics module's re-evaluated acceleration M^-1 (Q - f) is that a; it
  // evaluates Q with the forces before the event (its events apply after its commit), hence Q_before.
  void restart(const Eigen::VectorXd& q, const Eigen::VectorXd& v_in, double t, core::Commit& done) {
    const int n = model_.n();
    const Eigen::VectorXd dv = scene_model::impact_velocity_change(model_, q, v_in, t);
    const Eigen::VectorXd v = v_in + dv;
    const scene_model::InitialState consistent = scene_model::consistent_initial_state(model_, q, v, t);
    const scene_model::ActiveSet after = model_.active();
    model_.set_active(before_.active);
    const Eigen::VectorXd Q_before = model_.Q(q, v, t);
    model_.set_active(after);
    done.dv = (done.dv.size() == n ? done.dv : Eigen::VectorXd::Zero(n)) + dv;
    done.f = Q_before - model_.mass().cwiseProduct(consistent.a);
    require_solver("ConCommit").restart(consistent.lambda, q, v, t);
  }

  // The step's size (Pass.h, ConCommit.h, Step.h; 0: the Hello's): the solver follows a change.
  void use_step(double h) {
    if (h == 0.0) h = hello_h_;
    if (!(h > 0.0) || !std::isfinite(h)) {
      throw Error(ErrorCode::bad_message, "the step's h is " + std::to_string(h) + ", expected a finite step > 0");
    }
    if (h == h_) return;
    require_solver("Pass").set_step(h);
    h_ = h;
  }

  // The rows and forces as after the scene's events `fired` (Init's restart, Restore, Rollback), replayed from the
  // initial ones; `what` names the field when the number of flags is not the scene's.
  void set_fired(const std::vector<bool>& fired, const char* what) {
    if (fired.size() != events_.fired().size()) {
      throw Error(ErrorCode::bad_message, std::string(what) + " has " + std::to_string(fired.size()) + " flags, the scene " +
                                              std::to_string(events_.fired().size()) + " events");
    }
    model_.set_active(model_.initial_active());
    events_.restore(fired, model_);
  }

  // Rollback of the last commit (step k): back to the state saved before it, exactly.
  void rollback(std::int64_t k) {
    auto& solver = require_solver("Rollback");
    if (before_.of_step != k || committed_step_ != k) {
      throw Error(ErrorCode::bad_message, "Rollback.step is " + std::to_string(k) + ", but the last commit is of step " +
                                              std::to_string(committed_step_) +
                                              (before_.of_step == k ? " (step " + std::to_string(k) + " was rolled back already)" : ""));
    }
    q_prev_ = before_.q_prev;
    // The fired flags (replayed from the initial rows), then the active rows exactly.
    set_fired(before_.fired, "Rollback");
    model_.set_active(before_.active);
    solver.restore(before_.solver);
    committed_step_ = before_.step;
    before_.of_step = -1;
  }

  static void put_commit(const core::Commit& c, wire::ConCommitted* done) {
    for (const auto& name : c.events) done->add_events(name);
    wire::put_corrections(c, done->mutable_dq(), done->mutable_dv(), done->mutable_f());
    done->set_projection_iterations(c.projection_iterations);
  }

  // The solver of this module as the stepper's constraint port (the pass link).
  class LocalConstraint final : public core::ConstraintPort {
   public:
    explicit LocalConstraint(Session& session) : session_(session) {}
    const core::PassForce& pass(std::int64_t k, double t, double h, const core::PassPoint& at) override {
      session_.use_step(h);
      PassInput& in = session_.pass_input_;
      in.step = k;
      in.t = t;
      in.q = at.q;
      in.v = at.v;
      in.w = at.w;
      in.hq = at.hq;
      in.a_free = at.a_free;
      PassOutput out = session_.require_solver("Pass").pass(in);
      force_.lambda = std::move(out.lambda);
      force_.f = std::move(out.f);
      force_.cond_s = out.cond_s;
      return force_;
    }
    void commit(std::int64_t k, double t, double h, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
                core::Commit& out) override {
      session_.use_step(h);
      session_.commit_at(k, t, q, v, out);
    }
    void rollback(std::int64_t k) override { session_.rollback(k); }

   private:
    Session& session_;
    core::PassForce force_;
  };

  // The pass link of Hello.peer_endpoint: a socket to the dynamics module's, or link 1 of its
  // shared-memory segment ("shm://NAME").
  void open_pass_link(const wire::Hello& hello, int n) {
    const std::chrono::milliseconds timeout(hello.peer_timeout_ms());
    peer_segment_.reset();
    if (hello.peer_endpoint().rfind(wire::kShmScheme, 0) == 0) {
      peer_segment_ = wire::open_module_segment(hello.peer_endpoint().substr(wire::kShmScheme.size()), hello.shm_token(),
                                                "constraint", "Hello.peer_endpoint", false);
      pass_link_ = std::make_unique<PassLinkDynamics>(peer_segment_, model_.nq(), n, timeout, hello.peer_session());
      return;
    }
    if (!ctx_) throw Error(ErrorCode::handshake, "constraint module: Hello.peer_endpoint needs a socket transport");
    std::optional<wire::CurveClient> curve;
    if (!hello.peer_server_key().empty()) {
      if (!security_) {
        throw Error(ErrorCode::handshake, "constraint module: Hello.peer_server_key: this module has no CURVE key (--curve-key)");
      }
      curve = wire::CurveClient{security_->key, hello.peer_server_key()};
    } else if (!wire::is_private_endpoint(hello.peer_endpoint())) {
      throw Error(ErrorCode::handshake, "constraint module: Hello.peer_endpoint " + hello.peer_endpoint() +
                                            " is off loopback: the pass link needs CURVE (Hello.peer_server_key)");
    }
    pass_link_ = std::make_unique<PassLinkDynamics>(*ctx_, model_.nq(), n, hello.peer_endpoint(), timeout, curve, hello.peer_session());
  }

  // One pass of METHOD.md section 1 on the pass link: core::Stepper, with this module's solver as
  // its constraint port and the dynamics module behind the pass-link socket as its dynamics port.
  void run_step(const wire::Step& st, wire::StepDone* done) {
    if (!pass_link_) throw Error(ErrorCode::bad_message, "Step without a pass link (Hello.peer_endpoint)");
    const auto stats0 = pass_link_->stats();
    if (!st.commit_previous()) stepper_->drop_pending();
    pass_link_->set_omit(wire::omit_mask(solver_->needs()));  // its rows are this step's now
    const double h = st.h() == 0.0 ? hello_h_ : st.h();
    // On the fixed grid t = t0 + k h, the next step is most likely k + 1 at t0 + (k + 1) h: speculate on it
    // (the dynamics module answers each Apply with that step's predicted point; docs/protocol.md). Not over
    // shared memory, where the Predict it saves costs less than the speculation added to every Apply.
    const bool grid = !peer_segment_ && st.t() == t0_ + static_cast<double>(st.step()) * h;
    pass_link_->plan_next(grid ? st.step() + 1 : 0, t0_ + static_cast<double>(st.step() + 1) * h, h);
    stepper_->step(st.step(), st.t(), h, step_);
    if (st.report_prediction()) wire::put(step_.q_predicted, done->mutable_q_predicted());
    wire::put(step_.q, done->mutable_q());
    wire::put(step_.v, done->mutable_v());
    wire::put(step_.lambda, done->mutable_lambda());
    done->set_passes(step_.passes);
    done->set_converged(step_.converged);
    done->set_cond_s(step_.cond_s);
    put_commit(step_.commit, done->mutable_committed());
    done->set_messages(pass_link_->stats().messages - stats0.messages);
    done->set_bytes(pass_link_->stats().bytes - stats0.bytes);
  }

  // Step.count > 1 (transport shm): the steps one after another, each one's StepDone sent as it is
  // done (wire::Emitter), the last as this request's reply. A new request of the coordinator stops it.
  void run_batch(const wire::Step& st, wire::Reply& reply) {
    wire::Emitter* emitter = wire::current_emitter();
    if (!emitter) throw Error(ErrorCode::bad_message, "Step.count > 1 needs transport shm (a reply per step)");
    for (int j = 0; j < st.count(); ++j) {
      const std::int64_t k = st.step() + j;
      if (j > 0) {
        if (emitter->cancelled()) break;
        fault::at_step("constraint", k);
      }
      run_step(j == 0 ? st : batch_step(st, k), wire::fresh(reply.mutable_step_done()));
      if (j + 1 < st.count() && !emitter->emit(reply)) break;
    }
    if (emitter->cancelled()) {  // nobody waits for these any more
      reply.Clear();
      reply.mutable_error()->set_message("constraint module: the rest of the Step batch was cancelled by a new request");
    }
  }

  // Step k of the batch that `st` begins: at the coordinator's fixed t0 + k h, committing the step
  // before it, with the batch's rest (this step included) as its count.
  wire::Step batch_step(const wire::Step& st, std::int64_t k) const {
    wire::Step one = st;
    one.set_step(k);
    one.set_t(t0_ + static_cast<double>(k) * (st.h() == 0.0 ? hello_h_ : st.h()));
    one.set_commit_previous(true);
    one.set_count(static_cast<int>(st.step() + st.count() - k));
    return one;
  }

  // Step.count > 1 over sockets (docs/protocol.md "Steps in batches"): once the reply to the step before
  // `next` is sent, `next` is computed (wire::after_reply) while the coordinator reads that reply; the
  // coordinator's Step for it is then answered with it (answer_ahead). Where no socket serves the request
  // (transport direct) nothing goes ahead. Fault injection acts when the coordinator's Step comes, as
  // before: a module killed the instant it has sent a reply could lose it in ZeroMQ's queue either way.
  void go_ahead(const wire::Step& next) {
    if (next.count() < 1) return;  // the batch's last step was answered
    (void)wire::after_reply([this, next] {
      ahead_.step = next.step();
      wire::Request request;
      *request.mutable_step() = next;
      // As a request would be answered: an error is this step's ErrorReply.
      wire::handle_request_into([this](const wire::Request& r, wire::Reply& out) { run_step(r.step(), wire::fresh(out.mutable_step_done())); },
                                request, ahead_.reply);
      ahead_.request = std::move(*request.mutable_step());
    });
  }

  // The request while a step was computed ahead: the coordinator's Step for it (same step, t and h) is
  // answered with it, and the next of the batch goes ahead; a Shutdown or a Hello (the next session, its
  // coordinator gone) drops it; anything else is refused (the modules are a step further than it assumes).
  // False: not answered here.
  bool answer_ahead(const wire::Request& request, wire::Reply& reply) {
    const wire::Step& want = ahead_.request;
    const std::int64_t k = ahead_.step;
    ahead_.step = -1;
    if (request.has_shutdown() || request.has_hello()) return false;
    const bool same = request.has_step() && request.step().step() == k && request.step().t() == want.t() &&
                      request.step().h() == want.h() && request.step().count() <= 1;
    if (!same) {
      throw Error(ErrorCode::bad_message, "constraint module: step " + std::to_string(k) +
                                              " of the Step batch was computed ahead; a " +
                                              (request.has_step() ? "Step of step " + std::to_string(request.step().step())
                                                                  : std::string("request of another kind")) +
                                              " cannot follow it (docs/protocol.md \"Steps in batches\")");
    }
    reply.Swap(&ahead_.reply);  // no copy of its vectors
    if (!reply.has_error() && want.count() > 1) go_ahead(batch_step(want, k + 1));
    return true;
  }

  Solver& require_solver(const char* what) {
    if (!solver_) throw Error(ErrorCode::bad_message, std::string(what) + " before Hello");
    return *solver_;
  }

  struct Ahead {              // a step of a batch computed ahead, over sockets (go_ahead)
    std::int64_t step = -1;   // -1: none
    wire::Step request;       // the Step it answers
    wire::Reply reply;        // its StepDone or ErrorReply
  } ahead_;
  scene_model::Model model_;  // the solver holds a reference: replaced in place on an event
  scene_model::EventMonitor events_;
  std::uint64_t digest_;
  std::unique_ptr<Solver> solver_;
  zmq::context_t* ctx_;
  std::shared_ptr<wire::ModuleSecurity> security_;
  std::unique_ptr<PassLinkDynamics> pass_link_;  // the dynamics module, when the handshake set one up
  std::shared_ptr<wire::shm::Segment> segment_;       // this module's (transport shm)
  std::shared_ptr<wire::shm::Segment> peer_segment_;  // the dynamics module's, for the pass link over shm
  LocalConstraint local_{*this};
  std::unique_ptr<core::Stepper> stepper_;       // the steps of the pass link
  core::StepResult step_;
  core::Commit commit_;
  PassInput pass_input_;
  Eigen::VectorXd q_prev_;
  std::int64_t committed_step_ = 0;
  double hello_h_ = 0.0, h_ = 0.0;  // Hello.h; the step size the solver has now
  double t0_ = 0.0;                 // Hello.t0
  bool restart_at_events_ = false;   // Hello.solver.restart_at_events
  struct BeforeCommit {          // the state before the last commit (Rollback)
    std::int64_t of_step = -1;   // the commit it precedes (-1: none to undo)
    std::int64_t step = 0;       // committed_step_ then
    Eigen::VectorXd q_prev;
    std::vector<double> solver;  // Solver::save()
    std::vector<bool> fired;
    scene_model::ActiveSet active;
  } before_;
};

}  // namespace

wire::Handler make_handler(const std::string& scene_path) {
  return wire::make_session<Session>("constraint", scene_path, nullptr).second;
}

wire::InPlaceHandler make_direct_handler(const std::string& scene_path) {
  return wire::make_direct_handler<Session>("constraint", scene_path);
}

int run_server(zmq::context_t& ctx, const wire::ServeOptions& options) {
  return wire::serve_session<Session>("constraint", ctx, options);
}

}  // namespace stagger::constraint
