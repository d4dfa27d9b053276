// The modules as the stepper's ports: Predict, Evaluate, Apply, Commit (dynamics); Pass, ConCommit
// (constraint); Step (the pass link). Each call names its request, step and t when it fails.
#include "ports.hpp"

#include <algorithm>
#include <utility>

#include "stagger_core/error.hpp"
#include "stagger_core/events.hpp"
#include "stagger/fault.hpp"
#include "stagger/points.hpp"
#include "stagger/vectors.hpp"

namespace stagger::coordinator {

namespace {

// A Predict of step k to t, of size h, with predictor 0..3 (the previous commit's fields are the caller's).
wire::Predict* fill_predict(wire::Request& request, std::int64_t k, double t, double h, int predictor) {
  wire::Predict* p = wire::fresh(request.mutable_predict());
  p->set_step(k);
  p->set_t(t);
  p->set_h(h);
  p->set_predictor(predictor);
  return p;
}

void get_optional(const wire::Doubles& in, int n, const char* field, Eigen::VectorXd& out) {
  if (in.empty()) out.resize(0);
  else wire::get_into(in, n, field, out);
}

}  // namespace

const core::PassPoint& WireDynamics::predict(std::int64_t k, double t, double h, int predictor,
                                             const core::Commit* previous) {
  k_ = k;
  t_ = t;
  wire::Predict* p = fill_predict(request_, k, t, h, predictor);
  if (previous) {
    p->set_commit_previous(true);
    wire::put_corrections(*previous, p->mutable_dq(), p->mutable_dv(), p->mutable_f());
  }
  return call_point("Predict");
}

const core::PassPoint& WireDynamics::evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) {
  wire::Evaluate* e = request_.mutable_evaluate();
  wire::put(q, e->mutable_q());
  wire::put(v, e->mutable_v());
  return call_point("Evaluate");
}

const core::PassPoint& WireDynamics::apply(const Eigen::VectorXd& f) {
  wire::put(f, request_.mutable_apply()->mutable_f());
  return call_point("Apply");
}

void WireDynamics::commit(const core::Commit& commit) { commit_at(k_, t_, commit); }

void WireDynamics::commit_at(std::int64_t k, double t, const core::Commit& commit) {
  wire::Request request;
  wire::Commit* c = request.mutable_commit();
  wire::put_corrections(commit, c->mutable_dq(), c->mutable_dv(), c->mutable_f());
  link_.call(request, wire::Reply::kAck, "Commit", k, t);
}

const core::PassPoint& WireDynamics::call_point(const char* what) {
  link_.call_into(request_, reply_, wire::Reply::kPoint, what, k_, t_);
  wire::get_into(reply_.point(), nq_, n_, point_);
  return point_;
}

SplitDynamics::SplitDynamics(const std::vector<ModuleLink*>& links, const std::vector<SubsystemPart>& parts, int nq, int n,
                             const scene_model::Model* interface, scene_model::SceneDescription scene)
    : slots_(parts.size()), nq_(nq), n_(n), scene_(std::move(scene)) {
  if (interface) interface_.emplace(*interface);
  for (std::size_t i = 0; i < parts.size(); ++i) {
    slots_[i].link = links.at(i);
    slots_[i].part = &parts[i];
  }
  for (Eigen::VectorXd* x : {&point_.q, &point_.hq}) x->setZero(nq);
  for (Eigen::VectorXd* x : {&point_.v, &point_.w, &point_.a_free}) x->setZero(n);
}

template <class Fill>
void SplitDynamics::exchange(const char* what, wire::Reply::BodyCase expected, Fill fill) {
  for (Slot& slot : slots_) {
    fill(slot);
    slot.link->send(slot.request, slot.reply, expected, what, k_, t_);
  }
  for (Slot& slot : slots_) slot.link->receive(slot.request, slot.reply, expected, what, k_, t_);
}

template <class Fill>
const core::PassPoint& SplitDynamics::exchange_point(const char* what, Fill fill) {
  exchange(what, wire::Reply::kPoint, fill);
  for (Slot& slot : slots_) {
    const scene_model::SubsystemIndex& at = slot.part->index;
    wire::get_into(slot.reply.point(), slot.part->nq, slot.part->n, slot.point);
    scene_model::scatter(slot.point.q, at.q, point_.q);
    scene_model::scatter(slot.point.hq, at.q, point_.hq);
    scene_model::scatter(slot.point.v, at.v, point_.v);
    scene_model::scatter(slot.point.w, at.v, point_.w);
    scene_model::scatter(slot.point.a_free, at.v, point_.a_free);
  }
  if (interface_) add_interface();
  return point_;
}

void SplitDynamics::add_interface() {
  q_if_ = interface_->Q(point_.q, point_.v, t_);
  a_if_ = interface_->inv_mass().cwiseProduct(q_if_);
  point_.a_free += a_if_;
  point_.w += delta_ * a_if_;
}

void SplitDynamics::switch_interface(const std::vector<std::string>& fired) {
  if (!interface_) return;
  for (const std::string& name : fired) {
    if (const int i = scene_model::find_event(scene_, name); i >= 0) {
      scene_model::apply_event_forces(scene_, static_cast<std::size_t>(i), *interface_);
    }
  }
}

void SplitDynamics::restore_events(const std::vector<bool>& fired) {
  if (!interface_) return;
  for (std::size_t i = 0; i < fired.size() && i < scene_.events.size(); ++i) {
    if (fired[i]) scene_model::apply_event_forces(scene_, i, *interface_);
  }
}

void SplitDynamics::prepare_commit(const core::Commit& commit, double t) {
  if (commit.f.size() == 0 || !interface_) {
    commit_f_ = commit.f;
    return;
  }
  // The committed state: the last iterate (point_) with the commit's corrections.
  if (commit.dq.size() != 0) interface_->integrate(point_.q, commit.dq, q_c_);
  else q_c_ = point_.q;
  const Eigen::VectorXd v_c = commit.dv.size() != 0 ? Eigen::VectorXd(point_.v + commit.dv) : point_.v;
  commit_f_ = commit.f - interface_->Q(q_c_, v_c, t);
}

void SplitDynamics::put_part(const core::Commit& commit, Slot& slot, wire::Doubles* dq, wire::Doubles* dv, wire::Doubles* f) {
  const std::vector<int>& at = slot.part->index.v;
  const std::pair<const Eigen::VectorXd*, wire::Doubles*> fields[] = {{&commit.dq, dq}, {&commit.dv, dv}, {&commit_f_, f}};
  for (const auto& [whole, out] : fields) {
    if (whole->size() == 0) continue;
    scene_model::gather_into(*whole, at, slot.buffer);
    wire::put(slot.buffer, out);
  }
}

const core::PassPoint& SplitDynamics::predict(std::int64_t k, double t, double h, int predictor, const core::Commit* previous) {
  if (previous) {
    prepare_commit(*previous, t_);  // at the previous step's t, with the forces before its events
    switch_interface(previous->events);
  }
  k_ = k;
  t_ = t;
  delta_ = 0.5 * h;
  return exchange_point("Predict", [&](Slot& slot) {
    wire::Predict* p = fill_predict(slot.request, k, t, h, predictor);
    if (previous) {
      p->set_commit_previous(true);
      put_part(*previous, slot, p->mutable_dq(), p->mutable_dv(), p->mutable_f());
      for (const std::string& name : previous->events) p->add_fired(name);
    }
  });
}

const core::PassPoint& SplitDynamics::evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) {
  return exchange_point("Evaluate", [&](Slot& slot) {
    wire::Evaluate* e = slot.request.mutable_evaluate();
    scene_model::gather_into(q, slot.part->index.q, slot.buffer);
    wire::put(slot.buffer, e->mutable_q());
    scene_model::gather_into(v, slot.part->index.v, slot.buffer);
    wire::put(slot.buffer, e->mutable_v());
  });
}

const core::PassPoint& SplitDynamics::apply(const Eigen::VectorXd& f) {
  if (interface_) f_ = f - q_if_;  // the interface forces at the point this pass started from
  const Eigen::VectorXd& sent = interface_ ? f_ : f;
  return exchange_point("Apply", [&](Slot& slot) {
    scene_model::gather_into(sent, slot.part->index.v, slot.buffer);
    wire::put(slot.buffer, slot.request.mutable_apply()->mutable_f());
  });
}

void SplitDynamics::commit(const core::Commit& commit) {
  prepare_commit(commit, t_);
  switch_interface(commit.events);
  exchange("Commit", wire::Reply::kAck, [&](Slot& slot) {
    wire::Commit* c = wire::fresh(slot.request.mutable_commit());
    put_part(commit, slot, c->mutable_dq(), c->mutable_dv(), c->mutable_f());
    for (const std::string& name : commit.events) c->add_fired(name);
  });
}

const core::PassForce& WireConstraint::pass(std::int64_t k, double t, double h, const core::PassPoint& at) {
  wire::Pass* pass = pass_request_.mutable_pass();
  pass->set_step(k);
  pass->set_t(t);
  pass->set_h(h);
  wire::put(at, pass->mutable_point());
  link_.call_into(pass_request_, force_reply_, wire::Reply::kForce, "Pass", k, t);
  const wire::ConForce& force = force_reply_.force();
  wire::get_into(force.lambda(), model_.m(), "ConForce.lambda", force_.lambda);
  wire::get_into(force.f(), model_.n(), "ConForce.f", force_.f);
  force_.cond_s = force.cond_s();
  return force_;
}

void get_commit(const wire::ConCommitted& in, int n, core::Commit& out) {
  get_optional(in.dq(), n, "ConCommitted.dq", out.dq);
  get_optional(in.dv(), n, "ConCommitted.dv", out.dv);
  get_optional(in.f(), n, "ConCommitted.f", out.f);
  out.events.assign(in.events().begin(), in.events().end());
  out.projection_iterations = in.projection_iterations();
}

void WireConstraint::commit(std::int64_t k, double t, double h, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
                            core::Commit& out) {
  wire::ConCommit* c = commit_request_.mutable_con_commit();
  c->set_step(k);
  c->set_t(t);
  c->set_h(h);
  wire::put(q, c->mutable_q());
  wire::put(v, c->mutable_v());
  link_.call_into(commit_request_, committed_reply_, wire::Reply::kCommitted, "ConCommit", k, t);
  get_commit(committed_reply_.committed(), model_.n(), out);
}

void PassLinkRunner::step(std::int64_t k, double t, double h, core::StepResult& out) {
  // A failure of the dynamics module on the pass link comes back with ErrorReply.origin "dynamics":
  // the link names that module (con_.watch_also(dyn_)).
  const bool in_batch = batch_seq_ != 0 && k == batch_next_ && k <= batch_last_;
  if (in_batch && shared_batches_) {
    con_.receive_into(batch_seq_, reply_, wire::Reply::kStepDone, "Step", k, t);
  } else {
    // Over sockets a step of the batch in progress is asked with a Step of its own (no count): the
    // constraint module began it when it sent the previous step's reply, and answers once it is done.
    const std::int64_t count =
        !in_batch && max_batch_ > 1 && planned_last_ > k ? std::min<std::int64_t>(max_batch_, planned_last_ - k + 1) : 1;
    wire::Step* st = wire::fresh(request_.mutable_step());
    st->set_step(k);
    st->set_t(t);
    st->set_h(h);
    st->set_commit_previous(has_pending_);
    st->set_report_prediction(report_prediction_);
    if (count > 1) st->set_count(static_cast<int>(count));
    con_.call_into(request_, reply_, wire::Reply::kStepDone, "Step", k, t);
    if (!in_batch) {
      batch_seq_ = count > 1 ? request_.seq() : 0;
      batch_last_ = k + count - 1;
    }
  }
  batch_next_ = k + 1;
  const wire::StepDone& done = reply_.step_done();
  const int n = model_.n();
  wire::get_into(done.q(), model_.nq(), "StepDone.q", out.q);
  wire::get_into(done.v(), n, "StepDone.v", out.v);
  if (report_prediction_) wire::get_into(done.q_predicted(), model_.nq(), "StepDone.q_predicted", out.q_predicted);
  wire::get_into(done.lambda(), model_.m(), "StepDone.lambda", out.lambda);
  out.phi = model_.phi(out.q, out.v, t);
  out.passes = done.passes();
  out.converged = done.converged();
  out.cond_s = done.cond_s();
  get_commit(done.committed(), n, out.commit);
  stats_.messages += done.messages();
  stats_.bytes += done.bytes();
  pending_ = out.commit;
  has_pending_ = true;
  k_ = k;
  t_ = t;
}

namespace {

void send_rollback(ModuleLink& link, std::int64_t k, double t) {
  wire::Request request;
  request.mutable_rollback()->set_step(k);
  (void)link.call(request, wire::Reply::kAck, "Rollback", k, t);
}

}  // namespace

void WireConstraint::rollback(std::int64_t k) { send_rollback(link_, k, 0.0); }

void PassLinkRunner::rollback(std::int64_t k) {
  send_rollback(con_, k, t_);
  has_pending_ = false;
  batch_seq_ = 0;
}

void PassLinkRunner::flush() {
  if (!has_pending_) return;
  has_pending_ = false;
  // The run ended inside a batch (a warning that stops it): the constraint module has begun step k + 1,
  // ahead, and its first message on the pass link committed step k in the dynamics module already.
  if (batch_seq_ != 0 && batch_next_ <= batch_last_) return;
  dynamics_port_.commit_at(k_, t_, pending_);
}

void FaultyRunner::step(std::int64_t k, double t, double h, core::StepResult& out) {
  fault::at_step("coordinator", k);
  inner_->step(k, t, h, out);
}

}  // namespace stagger::coordinator
