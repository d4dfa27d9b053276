// The transport edge of the constraint module: Request -> Solver -> Reply.
#include <memory>
#include <optional>

#include "constraint_module/server.hpp"
#include "stagger_core/solver.hpp"
#include "stagger_core/events.hpp"
#include "stagger_core/model.hpp"
#include "scene_io/scene.hpp"
#include "stagger/module_session.hpp"
#include "stagger/channel.hpp"
#include "stagger_core/error.hpp"
#include "stagger/fault.hpp"
#include "stagger/vectors.hpp"

namespace stagger::constraint {

namespace {

class Session {
 public:
  Session(const std::string& scene_path, zmq::context_t* ctx, std::shared_ptr<wire::ModuleSecurity> security)
      : Session(scene_model::load_scene_file(scene_path), ctx, std::move(security)) {}
  Session(const scene_model::LoadedScene& loaded, zmq::context_t* ctx, std::shared_ptr<wire::ModuleSecurity> security)
      : model_(loaded.description()), events_(loaded.description(), model_), digest_(scene_model::scene_digest(loaded.scene)),
        ctx_(ctx), security_(std::move(security)) {}

  wire::Reply handle(const wire::Request& request) {
    wire::Reply reply;
    handle_into(request, reply);
    return reply;
  }

  /// Answers `request` in `reply`, which may hold an earlier answer: each body is emptied before it
  /// is written (wire::fresh), so a reply of the same type keeps its storage (transport direct).
  void handle_into(const wire::Request& request, wire::Reply& reply) {
    const int n = model_.n();
    const int m = model_.m();
    switch (request.body_case()) {
      case wire::Request::kHello: {
        const wire::Hello& hello = request.hello();
        *reply.mutable_hello() = wire::answer_hello(hello, "constraint", digest_, n, m);
        Settings settings;
        settings.method = hello.method();
        settings.eps = hello.eps();
        settings.h = hello.h();
        settings.t0 = hello.t0();
        for (const auto& [key, value] : hello.parameters()) {
          if (key == "gamma") settings.gamma = value;
          else if (key == "alpha") settings.alpha = value;
          else if (key == "beta") settings.beta = value;
          else throw Error(ErrorCode::handshake, "constraint module: Hello.parameters has unknown key '" + key + "'");
        }
        try {
          solver_ = make_solver(model_, settings);
        } catch (const std::invalid_argument& e) {
          throw Error(ErrorCode::handshake, std::string("constraint module: Hello.method/eps: ") + e.what());
        }
        if (!hello.peer_endpoint().empty()) {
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
          dynamics_ = std::make_unique<wire::Client>(*ctx_, "dynamics module (pass link)", hello.peer_endpoint(), false,
                                                     std::chrono::milliseconds(hello.peer_timeout_ms()), curve);
          reply.mutable_hello()->set_pass_link(true);
        }
        return;
      }
      case wire::Request::kInit: {
        auto& solver = require_solver("Init");
        q_prev_ = wire::get(request.init().q(), n, "Init.q");
        const Eigen::VectorXd v0 = wire::get(request.init().v(), n, "Init.v");
        solver.init(q_prev_, v0, wire::get(request.init().lambda(), m, "Init.lambda"));
        reply.mutable_ack();
        return;
      }
      case wire::Request::kPass:
        answer_pass(request.pass(), wire::fresh(reply.mutable_force()));
        return;
      case wire::Request::kConCommit: {
        const wire::ConCommit& c = request.con_commit();
        const Eigen::VectorXd q_in = wire::get(c.q(), n, "ConCommit.q");
        const Eigen::VectorXd v_in = wire::get(c.v(), n, "ConCommit.v");
        commit_at(c.step(), c.t(), q_in, v_in, wire::fresh(reply.mutable_committed()));
        return;
      }
      case wire::Request::kStep:
        run_step(request.step(), wire::fresh(reply.mutable_step_done()));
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
        events_.restore(std::vector<bool>(state.events_fired().begin(), state.events_fired().end()), model_);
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
    wire::get_into(pt.q(), n, field + ".q", in.q);
    wire::get_into(pt.v(), n, field + ".v", in.v);
    wire::get_into(pt.w(), n, field + ".w", in.w);
    wire::get_into(pt.hq(), n, field + ".hq", in.hq);
    wire::get_into(pt.a_free(), n, field + ".a_free", in.a_free);
    return solver.pass(in);
  }

  void commit_at(std::int64_t step, double t, const Eigen::VectorXd& q_in, const Eigen::VectorXd& v_in,
                 wire::ConCommitted* done) {
    auto& solver = require_solver("ConCommit");
    const CommitOutput out = solver.commit(step, t, q_in, v_in);
    committed_step_ = step;
    // The committed state, computed as the coordinator and the dynamics module compute it.
    Eigen::VectorXd q = q_in, v = v_in;
    if (out.dq.size() != 0) q += out.dq;
    if (out.dv.size() != 0) v += out.dv;
    if (!events_.empty()) {
      const scene_model::Model before = model_;
      for (const auto& name : events_.update(q_prev_, q, model_)) done->add_events(name);
      if (done->events_size() > 0) solver.remap(scene_model::row_map(before, model_), q, v, t);
    }
    q_prev_ = q;
    if (out.dq.size() != 0) wire::put(out.dq, done->mutable_dq());
    if (out.dv.size() != 0) wire::put(out.dv, done->mutable_dv());
    if (out.f.size() != 0) wire::put(out.f, done->mutable_f());
    done->set_projection_iterations(out.projection_iterations);
    last_commit_ = *done;
  }

  wire::Reply call_dynamics(wire::Request& request, wire::Reply::BodyCase expected, const char* what, std::int64_t step,
                            double t) {
    std::optional<wire::Reply> reply;
    try {
      reply = dynamics_->call(request);
    } catch (const Error& e) {
      // A reply that does not parse: "dynamics module (pass link): reply of N bytes ...".
      const std::string msg = e.what();
      const std::string prefix = "dynamics module (pass link): ";
      throw Error(e.code(), (msg.rfind(prefix, 0) == 0 ? msg.substr(prefix.size()) : msg) + " on the pass link during " + what,
                  step, t);
    }
    if (!reply) {
      throw Error(ErrorCode::timeout, "did not answer " + std::string(what) + " within " +
                                          std::to_string(dynamics_->timeout().count()) + " ms on the pass link", step, t);
    }
    if (reply->has_error()) {
      throw Error(ErrorCode::peer_failed, "refused " + std::string(what) + " on the pass link: " + reply->error().message());
    }
    if (reply->body_case() != expected) {
      throw Error(ErrorCode::bad_message, "dynamics module answered " + std::string(what) + " with the wrong type", step, t);
    }
    return *reply;
  }

  // The pass loop of METHOD.md section 1 on the pass link: the same fixed point as the
  // coordinator's loop (and the same arithmetic), one round trip per pass.
  void run_step(const wire::Step& st, wire::StepDone* done) {
    if (!dynamics_) throw Error(ErrorCode::bad_message, "Step without a pass link (Hello.peer_endpoint)");
    const int n = model_.n();
    const std::int64_t k = st.step();
    const double t = st.t();
    const auto stats0 = dynamics_->stats();
    wire::Request predict;
    wire::Predict* p = predict.mutable_predict();
    p->set_step(k);
    p->set_t(t);
    p->set_predictor(st.predictor());
    if (st.commit_previous()) {
      p->set_commit_previous(true);
      *p->mutable_dq() = last_commit_.dq();
      *p->mutable_dv() = last_commit_.dv();
      *p->mutable_f() = last_commit_.f();
    }
    wire::Reply point = call_dynamics(predict, wire::Reply::kPoint, "Predict", k, t);
    Eigen::VectorXd qk = wire::get(point.point().q(), n, "DynPoint.q"), vk = wire::get(point.point().v(), n, "DynPoint.v");
    Eigen::VectorXd phi_prev = model_.phi(qk, vk, t), phi_k;
    int passes = 0;
    bool converged = st.max_passes() <= 1;
    double cond_s = 0.0;
    PassOutput out;
    for (;;) {
      ++passes;
      out = pass_at(point.point(), k, t, "DynPoint");
      cond_s = std::max(cond_s, out.cond_s);
      wire::Request apply;
      wire::put(out.f, apply.mutable_apply()->mutable_f());
      point = call_dynamics(apply, wire::Reply::kPoint, "Apply", k, t);
      qk = wire::get(point.point().q(), n, "DynPoint.q");
      vk = wire::get(point.point().v(), n, "DynPoint.v");
      phi_k = model_.phi(qk, vk, t);
      const bool small = (phi_k - phi_prev).lpNorm<Eigen::Infinity>() <= st.tol();
      if (passes >= st.max_passes()) {
        if (passes > 1) converged = small;
        break;
      }
      if (small) {
        converged = true;
        break;
      }
      phi_prev = phi_k;
    }
    wire::put(qk, done->mutable_q());
    wire::put(vk, done->mutable_v());
    wire::put(out.lambda, done->mutable_lambda());
    done->set_passes(passes);
    done->set_converged(converged);
    done->set_cond_s(cond_s);
    commit_at(k, t, qk, vk, done->mutable_committed());
    done->set_messages(dynamics_->stats().messages - stats0.messages);
    done->set_bytes(dynamics_->stats().bytes - stats0.bytes);
  }

  Solver& require_solver(const char* what) {
    if (!solver_) throw Error(ErrorCode::bad_message, std::string(what) + " before Hello");
    return *solver_;
  }

  scene_model::Model model_;  // the solver holds a reference: replaced in place on an event
  scene_model::EventMonitor events_;
  std::uint64_t digest_;
  std::unique_ptr<Solver> solver_;
  zmq::context_t* ctx_;
  std::shared_ptr<wire::ModuleSecurity> security_;
  std::unique_ptr<wire::Client> dynamics_;  // the pass link, when the handshake set one up
  PassInput pass_input_;
  wire::ConCommitted last_commit_;          // what the next Predict commits in the dynamics module
  Eigen::VectorXd q_prev_;
  std::int64_t committed_step_ = 0;
};

}  // namespace

wire::Handler make_handler(const std::string& scene_path) {
  return scene_model::make_session<Session>("constraint", scene_path, nullptr).second;
}

wire::InPlaceHandler make_direct_handler(const std::string& scene_path) {
  return scene_model::make_direct_handler<Session>("constraint", scene_path);
}

int run_server(zmq::context_t& ctx, const wire::ServeOptions& options) {
  return scene_model::serve_session<Session>("constraint", ctx, options);
}

}  // namespace stagger::constraint
