// Internal: the two modules as the stepper's ports (core::DynamicsPort, core::ConstraintPort) over
// the coordinator's module links, and the pass link's step runner (one Step request per step, the
// constraint module runs core::Stepper itself).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "module_link.hpp"
#include "modules.hpp"
#include "stagger_core/model.hpp"
#include "stagger_core/stepper.hpp"

namespace stagger::coordinator {

class WireDynamics final : public core::DynamicsPort {
 public:
  WireDynamics(ModuleLink& link, int nq, int n) : link_(link), nq_(nq), n_(n) {}
  const core::PassPoint& predict(std::int64_t k, double t, double h, int predictor, const core::Commit* previous) override;
  const core::PassPoint& evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) override;
  const core::PassPoint& apply(const Eigen::VectorXd& f) override;
  /// A Commit request for the step last predicted (the end of the run, a checkpoint).
  void commit(const core::Commit& commit) override;
  /// The same at step k (after a resume, nothing has been predicted yet).
  void commit_at(std::int64_t k, double t, const core::Commit& commit);

 private:
  const core::PassPoint& call_point(const char* what);

  ModuleLink& link_;
  int nq_, n_;  // the sizes of q and of v
  std::int64_t k_ = 0;
  double t_ = 0.0;
  wire::Request request_;  // its storage kept from call to call (transport direct)
  wire::Reply reply_;
  core::PassPoint point_;
};

/// The dynamics modules of a scene split into subsystems as one dynamics port (docs/scaling.md
/// "Subsystems"): each request goes to every module before any reply is read, so that the modules
/// work at once; f and a commit's corrections are cut into each module's part (its velocities), the
/// points they answer are put together into the whole scene's. The forces between subsystems
/// (`interface`, a model of the scene's bodies with those forces only; null: none) are evaluated here at
/// each point: Q_if(q, v, t) joins the point's a_free and w (M^-1 Q_if, delta M^-1 Q_if) and is taken from
/// the f each module gets (f - Q_if), so every module integrates M a = Q_own + Q_if - B^T lambda.
class SplitDynamics final : public core::DynamicsPort {
 public:
  /// links[i] is the module of parts[i] (all three outlive this port).
  /// `scene`: for its events (each module is told which fired at a commit; the interface forces switch with them).
  SplitDynamics(const std::vector<ModuleLink*>& links, const std::vector<SubsystemPart>& parts, int nq, int n,
                const scene_model::Model* interface, scene_model::SceneDescription scene);
  const core::PassPoint& predict(std::int64_t k, double t, double h, int predictor, const core::Commit* previous) override;
  const core::PassPoint& evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) override;
  const core::PassPoint& apply(const Eigen::VectorXd& f) override;
  void commit(const core::Commit& commit) override;
  /// A resume: the interface forces as after the events that had fired (one flag per event of the scene).
  void restore_events(const std::vector<bool>& fired);

 private:
  struct Slot {
    ModuleLink* link = nullptr;
    const SubsystemPart* part = nullptr;
    wire::Request request;  // storage kept from call to call
    wire::Reply reply;
    core::PassPoint point;
    Eigen::VectorXd buffer;  // a part of a whole vector
  };
  // fill(slot) writes each slot's request; all are sent, then every reply (of type `expected`) read.
  template <class Fill>
  void exchange(const char* what, wire::Reply::BodyCase expected, Fill fill);
  // The exchange of a request answered by a point: the parts put together into point_.
  template <class Fill>
  const core::PassPoint& exchange_point(const char* what, Fill fill);
  // A commit's corrections, each module's part (its velocities); prepare_commit first.
  void put_part(const core::Commit& commit, Slot& slot, wire::Doubles* dq, wire::Doubles* dv, wire::Doubles* f);
  // The commit's f less the interface forces at the corrected state (q (+) dq, v + dv) at t, into commit_f_.
  void prepare_commit(const core::Commit& commit, double t);
  // The interface forces at point_ (t_): into q_if_, and into point_'s a_free and w.
  void add_interface();
  // After a commit whose events fired: the interface forces they add or remove.
  void switch_interface(const std::vector<std::string>& fired);

  std::vector<Slot> slots_;
  int nq_, n_;
  std::optional<scene_model::Model> interface_;
  scene_model::SceneDescription scene_;
  std::int64_t k_ = 0;
  double t_ = 0.0, delta_ = 0.0;
  core::PassPoint point_;
  Eigen::VectorXd q_if_, a_if_, f_, commit_f_, q_c_;  // their storage kept from call to call
};

class WireConstraint final : public core::ConstraintPort {
 public:
  /// `model` gives the number of active rows (events change it between steps).
  WireConstraint(ModuleLink& link, const scene_model::Model& model) : link_(link), model_(model) {}
  const core::PassForce& pass(std::int64_t k, double t, double h, const core::PassPoint& at) override;
  void commit(std::int64_t k, double t, double h, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
              core::Commit& out) override;
  void rollback(std::int64_t k) override;

 private:
  ModuleLink& link_;
  const scene_model::Model& model_;
  wire::Request pass_request_, commit_request_;
  wire::Reply force_reply_, committed_reply_;
  core::PassForce force_;
};

/// ConCommitted -> core::Commit (empty fields stay empty; others must have n entries).
void get_commit(const wire::ConCommitted& in, int n, core::Commit& out);

/// The pass link: the constraint module runs the step with the dynamics module directly (one round
/// trip per pass); the coordinator sends one Step and reads StepDone.
class PassLinkRunner final : public core::StepRunner {
 public:
  /// The stepper's settings went to the constraint module in the handshake (Hello.solver).
  PassLinkRunner(ModuleLink& constraint, WireDynamics& dynamics_port, const scene_model::Model& model)
      : con_(constraint), dynamics_port_(dynamics_port), model_(model) {}
  void step(std::int64_t k, double t, double h, core::StepResult& out) override;
  const core::Commit* pending() const override { return has_pending_ ? &pending_ : nullptr; }
  void flush() override;
  /// Rollback to the constraint module; the next Step goes without commit_previous.
  void rollback(std::int64_t k) override;
  /// Ask for the predictor's q with every step (the error estimate of --rtol).
  void report_prediction(bool on) { report_prediction_ = on; }
  /// Up to `count` steps per Step request (Step.count). `shared`: transport shm, each StepDone read from
  /// the ring as it comes; else (sockets) each following step asked with its own Step, which the
  /// constraint module has begun computing when it sent the previous reply (docs/protocol.md).
  void allow_batches(int count, bool shared) {
    max_batch_ = count;
    shared_batches_ = shared;
  }
  /// The steps from the next one to `last` will be asked in order, at the fixed h, at t = t0 + k h and
  /// without a rollback: they may go to the constraint module in batches. 0: no such promise.
  void plan(std::int64_t last) { planned_last_ = last; }
  /// Counted by the constraint module on the pass link.
  const wire::ChannelStats& pass_link_stats() const { return stats_; }

 private:
  ModuleLink& con_;
  WireDynamics& dynamics_port_;
  const scene_model::Model& model_;
  core::Commit pending_;
  bool has_pending_ = false;
  std::int64_t k_ = 0;  // the last step
  double t_ = 0.0;
  bool report_prediction_ = false;
  wire::ChannelStats stats_;
  int max_batch_ = 1;
  bool shared_batches_ = false;
  std::int64_t planned_last_ = 0;
  std::uint64_t batch_seq_ = 0;  // the Step request of the batch in progress (0: none)
  std::int64_t batch_next_ = 0, batch_last_ = 0;
  wire::Request request_;
  wire::Reply reply_;
};

/// The coordinator's fault injection for the fault tests (STAGGER_FAULT_INJECT=coordinator:ACTION:STEP):
/// acts at the start of that step, then runs it. Installed only when the fault is armed.
class FaultyRunner final : public core::StepRunner {
 public:
  explicit FaultyRunner(std::unique_ptr<core::StepRunner> inner) : inner_(std::move(inner)) {}
  void step(std::int64_t k, double t, double h, core::StepResult& out) override;
  const core::Commit* pending() const override { return inner_->pending(); }
  void flush() override { inner_->flush(); }
  void rollback(std::int64_t k) override { inner_->rollback(k); }

 private:
  std::unique_ptr<core::StepRunner> inner_;
};

}  // namespace stagger::coordinator
