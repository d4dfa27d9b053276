// The transport edge of the constraint module: Request -> Solver -> Reply.
#include <memory>

#include "constraint_module/server.hpp"
#include "constraint_module/solver.hpp"
#include "scene_model/events.hpp"
#include "scene_model/model.hpp"
#include "stagger/channel.hpp"
#include "stagger/error.hpp"
#include "stagger/fault.hpp"
#include "stagger/vectors.hpp"

namespace stagger::constraint {

namespace {

class Session {
 public:
  Session(const scene::Scene& scene, std::uint64_t digest)
      : model_(scene), events_(scene, model_), digest_(digest) {}

  wire::Reply handle(const wire::Request& request) {
    wire::Reply reply;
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
        return reply;
      }
      case wire::Request::kInit: {
        auto& solver = require_solver("Init");
        q_prev_ = wire::get(request.init().q(), n, "Init.q");
        const Eigen::VectorXd v0 = wire::get(request.init().v(), n, "Init.v");
        solver.init(q_prev_, v0, wire::get(request.init().lambda(), m, "Init.lambda"));
        reply.mutable_ack();
        return reply;
      }
      case wire::Request::kPass: {
        auto& solver = require_solver("Pass");
        const wire::Pass& p = request.pass();
        const wire::DynPoint& pt = p.point();
        PassInput in;
        in.step = p.step();
        in.t = p.t();
        in.q = wire::get(pt.q(), n, "Pass.point.q");
        in.v = wire::get(pt.v(), n, "Pass.point.v");
        in.w = wire::get(pt.w(), n, "Pass.point.w");
        in.hq = wire::get(pt.hq(), n, "Pass.point.hq");
        in.a_free = wire::get(pt.a_free(), n, "Pass.point.a_free");
        const PassOutput out = solver.pass(in);
        wire::put(out.lambda, reply.mutable_force()->mutable_lambda());
        wire::put(out.f, reply.mutable_force()->mutable_f());
        reply.mutable_force()->set_cond_s(out.cond_s);
        return reply;
      }
      case wire::Request::kConCommit: {
        auto& solver = require_solver("ConCommit");
        const wire::ConCommit& c = request.con_commit();
        const Eigen::VectorXd q_in = wire::get(c.q(), n, "ConCommit.q");
        const Eigen::VectorXd v_in = wire::get(c.v(), n, "ConCommit.v");
        const CommitOutput out = solver.commit(c.step(), c.t(), q_in, v_in);
        committed_step_ = c.step();
        wire::ConCommitted* done = reply.mutable_committed();
        // The committed state, computed as the coordinator and the dynamics module compute it.
        Eigen::VectorXd q = q_in, v = v_in;
        if (out.dq.size() != 0) q += out.dq;
        if (out.dv.size() != 0) v += out.dv;
        if (!events_.empty()) {
          const scene_model::Model before = model_;
          for (const auto& name : events_.update(q_prev_, q, model_)) done->add_events(name);
          if (done->events_size() > 0) solver.remap(scene_model::row_map(before, model_), q, v, c.t());
        }
        q_prev_ = q;
        if (out.dq.size() != 0) wire::put(out.dq, done->mutable_dq());
        if (out.dv.size() != 0) wire::put(out.dv, done->mutable_dv());
        if (out.f.size() != 0) wire::put(out.f, done->mutable_f());
        done->set_projection_iterations(out.projection_iterations);
        return reply;
      }
      case wire::Request::kSnapshot: {
        auto& solver = require_solver("Snapshot");
        wire::ModuleState* state = reply.mutable_state();
        state->set_role("constraint");
        state->set_step(committed_step_);
        std::vector<double> values;
        pack(values, q_prev_);
        const std::vector<double> own = solver.save();
        values.insert(values.end(), own.begin(), own.end());
        for (double value : values) state->add_values(value);
        for (bool fired : events_.fired()) state->add_events_fired(fired);
        return reply;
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
        return reply;
      }
      case wire::Request::kShutdown:
        reply.mutable_ack();
        return reply;
      default:
        throw Error(ErrorCode::bad_message, "constraint module: unexpected request type (field " +
                                                std::to_string(static_cast<int>(request.body_case())) + ")");
    }
  }

 private:
  Solver& require_solver(const char* what) {
    if (!solver_) throw Error(ErrorCode::bad_message, std::string(what) + " before Hello");
    return *solver_;
  }

  scene_model::Model model_;  // the solver holds a reference: replaced in place on an event
  scene_model::EventMonitor events_;
  std::uint64_t digest_;
  std::unique_ptr<Solver> solver_;
  Eigen::VectorXd q_prev_;
  std::int64_t committed_step_ = 0;
};

}  // namespace

wire::Handler make_handler(const std::string& scene_path) {
  const scene_model::LoadedScene loaded = scene_model::load_scene_file(scene_path);
  auto session = std::make_shared<Session>(loaded.scene, scene_model::scene_digest(loaded.scene));
  return fault::wrap("constraint", [session](const wire::Request& r) { return session->handle(r); });
}

int run_server(zmq::context_t& ctx, const std::string& endpoint, bool bind, const std::string& scene_path,
               std::chrono::milliseconds idle_timeout) {
  const wire::Handler handler = make_handler(scene_path);
  zmq::socket_t socket = wire::open_server_socket(ctx, endpoint, bind);
  return wire::serve(socket, handler, idle_timeout) == wire::ServeResult::shutdown ? 0 : 3;
}

}  // namespace stagger::constraint
