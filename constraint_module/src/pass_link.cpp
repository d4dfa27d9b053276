#include "pass_link.hpp"

#include <utility>

#include "stagger_core/error.hpp"
#include "stagger/points.hpp"

namespace stagger::constraint {

namespace {

// Above this many velocities the speculation's copy of the next point (five vectors of n in every Apply's
// answer) costs more than the round trip of the Predict it saves.
constexpr int kSpeculateMaxN = 2048;

}  // namespace

PassLinkDynamics::PassLinkDynamics(zmq::context_t& ctx, int nq, int n, const std::string& endpoint, std::chrono::milliseconds timeout,
                                   const std::optional<wire::CurveClient>& curve, std::uint64_t session)
    : client_(ctx, "dynamics module (pass link)", endpoint, false, timeout, curve), nq_(nq), n_(n) {
  client_.set_session(session);  // the dynamics module's session (Hello.peer_session)
}

PassLinkDynamics::PassLinkDynamics(const std::shared_ptr<wire::shm::Segment>& segment, int nq, int n, std::chrono::milliseconds timeout,
                                   std::uint64_t session)
    : client_("dynamics module (pass link)", segment, 1, timeout), nq_(nq), n_(n) {
  client_.set_session(session);
  // While it waits on shared memory it watches the dynamics module's pid (from its segment) every
  // 50 ms at most: a module the coordinator did not start is named as soon as it is gone too.
  const std::int64_t pid = segment->header().server_pid;
  client_.set_liveness_check([pid] {
    if (!wire::shm::process_alive(pid)) throw Error(ErrorCode::peer_failed, "ended (its process is gone)");
  });
}

const core::PassPoint& PassLinkDynamics::predict(std::int64_t k, double t, double h, int predictor,
                                                 const core::Commit* previous) {
  k_ = k;
  t_ = t;
  predictor_ = predictor;
  // The last Apply's speculation is this step's predictor when the step is the one it was computed for and the
  // previous commit changed nothing: the next Apply tells the dynamics module to adopt it (no Predict).
  const bool plain = previous && previous->dq.size() == 0 && previous->dv.size() == 0 && previous->f.size() == 0 &&
                     previous->events.empty();
  if (has_speculation_ && plain && speculated_step_ == k && speculated_t_ == t && speculated_h_ == h &&
      speculated_predictor_ == predictor) {
    has_speculation_ = false;
    adopt_ = true;
    ++speculated_steps_;
    std::swap(adopted_, speculated_);
    return adopted_;
  }
  has_speculation_ = false;
  adopt_ = false;
  wire::Predict* p = request_.mutable_predict();
  p->Clear();
  p->set_step(k);
  p->set_t(t);
  p->set_h(h);
  p->set_predictor(predictor);
  p->set_omit(omit_);
  if (previous) {
    p->set_commit_previous(true);
    wire::put_corrections(*previous, p->mutable_dq(), p->mutable_dv(), p->mutable_f());
  }
  return call_point("Predict");
}

const core::PassPoint& PassLinkDynamics::evaluate(const Eigen::VectorXd&, const Eigen::VectorXd&) {
  has_speculation_ = adopt_ = false;
  throw Error(ErrorCode::bad_message, "the pass link runs fixed-point steps only (Newton goes through the coordinator)",
              k_, t_);
}

const core::PassPoint& PassLinkDynamics::apply(const Eigen::VectorXd& f) {
  wire::Apply* apply = request_.mutable_apply();
  wire::put(f, apply->mutable_f());
  apply->set_omit(omit_);
  apply->set_adopt(adopt_ ? k_ : 0);
  adopt_ = false;
  const bool speculate = next_step_ > 0 && n_ <= kSpeculateMaxN;
  if (speculate) {
    wire::Speculate* next = apply->mutable_speculate();
    next->set_step(next_step_);
    next->set_t(next_t_);
    next->set_h(next_h_);
    next->set_predictor(predictor_);
  } else {
    apply->clear_speculate();
  }
  const core::PassPoint& point = call_point("Apply");
  has_speculation_ = speculate && reply_.point().has_speculated();
  if (has_speculation_) {
    wire::get_into(reply_.point().speculated(), nq_, n_, speculated_, omit_);
    speculated_step_ = next_step_;
    speculated_t_ = next_t_;
    speculated_h_ = next_h_;
    speculated_predictor_ = predictor_;
  }
  return point;
}

void PassLinkDynamics::commit(const core::Commit&) {
  throw Error(ErrorCode::bad_message, "the pass link does not commit between steps (the coordinator does)", k_, t_);
}

const core::PassPoint& PassLinkDynamics::call_point(const char* what) {
  bool answered = false;
  try {
    answered = client_.call_into(request_, reply_);
  } catch (const Error& e) {
    // A reply that does not parse: "dynamics module (pass link): reply of N bytes ...".
    const std::string msg = e.what();
    const std::string prefix = client_.name() + ": ";
    throw Error(e.code(), (msg.rfind(prefix, 0) == 0 ? msg.substr(prefix.size()) : msg) + " on the pass link during " + what,
                k_, t_).from("dynamics");
  }
  if (!answered) {
    throw Error(ErrorCode::timeout, "did not answer " + std::string(what) + " within " +
                                        std::to_string(client_.timeout().count()) + " ms on the pass link", k_, t_)
        .from("dynamics");
  }
  if (reply_.has_error()) {
    throw Error(ErrorCode::peer_failed, "refused " + std::string(what) + " on the pass link: " + reply_.error().message())
        .from("dynamics");
  }
  if (reply_.body_case() != wire::Reply::kPoint) {
    throw Error(ErrorCode::bad_message, "answered " + std::string(what) + " with the wrong type on the pass link", k_, t_)
        .from("dynamics");
  }
  try {
    wire::get_into(reply_.point(), nq_, n_, point_, omit_);
  } catch (const Error& e) {
    throw Error(e.code(), std::string(e.what()) + " on the pass link, answering " + what, k_, t_).from("dynamics");
  }
  return point_;
}

}  // namespace stagger::constraint
