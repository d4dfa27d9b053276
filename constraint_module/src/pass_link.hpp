// The pass link from the constraint module's side: the dynamics module, reached over the socket it
// bound in the handshake, as the stepper's dynamics port (Predict, Apply; one round trip each).
#pragma once

#include <chrono>
#include <optional>
#include <string>

#include <zmq.hpp>

#include "stagger/channel.hpp"
#include "stagger_core/stepper.hpp"

namespace stagger::constraint {

class PassLinkDynamics final : public core::DynamicsPort {
 public:
  PassLinkDynamics(zmq::context_t& ctx, int nq, int n, const std::string& endpoint, std::chrono::milliseconds timeout,
                   const std::optional<wire::CurveClient>& curve, std::uint64_t session = 0);
  /// Transport shm: the pass link is link 1 of the dynamics module's segment.
  PassLinkDynamics(const std::shared_ptr<wire::shm::Segment>& segment, int nq, int n, std::chrono::milliseconds timeout,
                   std::uint64_t session);

  const core::PassPoint& predict(std::int64_t k, double t, double h, int predictor, const core::Commit* previous) override;
  const core::PassPoint& evaluate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) override;
  const core::PassPoint& apply(const Eigen::VectorXd& f) override;
  void commit(const core::Commit& commit) override;

  const wire::ChannelStats& stats() const { return client_.stats(); }
  /// The DynPoint fields the replies may leave empty from now on (wire::Omit; the solver's needs).
  void set_omit(std::uint32_t omit) { omit_ = omit; }
  /// The speculative predictor (docs/protocol.md): every Apply of the step in progress asks the dynamics module
  /// for step `step`'s predicted point at (t, h), the step that follows if the plan holds; the next predict()
  /// takes it without a round trip when it asks exactly that step after a commit without corrections or
  /// events. step 0: no speculation.
  void plan_next(std::int64_t step, double t, double h) {
    next_step_ = step;
    next_t_ = t;
    next_h_ = h;
  }
  /// The steps whose predictor came from a speculation, without a Predict.
  std::int64_t speculated_steps() const { return speculated_steps_; }

 private:
  // Sends `request_`, expects a DynPoint, unpacks it into point_. Failures name the pass link and
  // the request ("did not answer Apply within 10000 ms on the pass link").
  const core::PassPoint& call_point(const char* what);

  wire::Client client_;
  int nq_, n_;  // the sizes of q and of v
  std::int64_t k_ = 0;
  double t_ = 0.0;
  wire::Request request_;
  wire::Reply reply_;
  core::PassPoint point_;
  std::uint32_t omit_ = 0;
  // The speculation: the next step planned, the one the last Apply's answer carries (valid: it did), and the
  // point a predict() took from it (kept apart from point_, which the next Apply overwrites).
  std::int64_t next_step_ = 0;
  double next_t_ = 0.0, next_h_ = 0.0;
  int predictor_ = 0;
  bool has_speculation_ = false, adopt_ = false;
  std::int64_t speculated_step_ = 0;
  double speculated_t_ = 0.0, speculated_h_ = 0.0;
  int speculated_predictor_ = 0;
  core::PassPoint speculated_, adopted_;
  std::int64_t speculated_steps_ = 0;
};

}  // namespace stagger::constraint
