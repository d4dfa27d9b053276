// Run-time changes of the constraint set. Every process (coordinator, dynamics, constraint) runs
// its own monitor on the same committed q, so they agree bit for bit without a message.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "stagger_core/model.hpp"

namespace stagger::scene_model {

class EventMonitor {
 public:
  /// Validates the scene's events against the model (names, bodies); throws SceneError.
  EventMonitor(const SceneDescription& scene, const Model& model);

  bool empty() const { return events_.empty(); }

  /// After each committed step, with the previous and the new committed q (n): fires the events
  /// whose angle changed sign (each at most once), switches `model` to the changed active set
  /// (Model::set_active; its elements stay as they are), and returns the names of the events fired.
  std::vector<std::string> update(const Eigen::VectorXd& q_prev, const Eigen::VectorXd& q, Model& model);

  /// The residual of event `event` (in the scene's order) at q: the relative angle q[b] - q[a] - value,
  /// whose change of sign fires it.
  double residual(std::size_t event, const Eigen::Ref<const Eigen::VectorXd>& q) const {
    return residual(events_.at(event), q);
  }

  /// Event location (error-controlled steps, docs/method.md 5.12): for the step of size h from (q0, v0)
  /// to (q1, v1), the earliest fraction s in (0, 1] of the step at which the residual of an event not
  /// yet fired, interpolated by the cubic Hermite of q (v its derivative), leaves the sign it had at
  /// q0 (reaches 0 or crosses it); -1 where none does. Located to 1e-14 relative by bisection after
  /// a scan of 32 intervals.
  /// With the accelerations a0, a1 at both ends (local extrapolation, whose a is as accurate as q), the quintic
  /// Hermite instead (order 6 against 4: the crossing located in fewer cuts of the step).
  double first_crossing(const Eigen::VectorXd& q0, const Eigen::VectorXd& v0, const Eigen::VectorXd& q1,
                        const Eigen::VectorXd& v1, double h, const Eigen::VectorXd* a0 = nullptr,
                        const Eigen::VectorXd* a1 = nullptr) const;

  /// Which events have fired (one per event), and the restoration of that state: marks them fired
  /// and applies their changes to `model`, in the scene's order (checkpoints).
  std::vector<bool> fired() const;
  void restore(const std::vector<bool>& fired, Model& model);

 private:
  struct Entry {
    std::string name;
    int ia = -1, ib = -1;
    double value = 0.0;
    std::vector<std::string> add_constraints, release_constraints, add_forces, remove_forces;
    bool fired = false;
  };
  // The relative angle q[b] - q[a] (or its rate, of v), and the residual.
  static double relative(const Entry& e, const Eigen::Ref<const Eigen::VectorXd>& x) {
    return (e.ib >= 0 ? x[e.ib] : 0.0) - (e.ia >= 0 ? x[e.ia] : 0.0);
  }
  static double residual(const Entry& e, const Eigen::Ref<const Eigen::VectorXd>& q) { return relative(e, q) - e.value; }
  std::vector<Entry> events_;
};

/// For each row of `after`, its row index in `before` (-1: a new row).
std::vector<int> row_map(const Model& before, const Model& after);
/// The same from the active rows' ids (Model::active_row_ids) before and after.
std::vector<int> row_map(const std::vector<int>& before, const std::vector<int>& after);

/// The name event i of `scene` goes by: its own, or "event<i>" when it has none.
std::string event_name(const SceneDescription& scene, std::size_t i);
/// The index of the event that goes by `name`, or -1.
int find_event(const SceneDescription& scene, const std::string& name);
/// Switches the forces of `model` that event i of `scene` adds or removes, of those `model` has (a subsystem's
/// model, or the coordinator's model of the forces between subsystems, holds some of the scene's forces only).
void apply_event_forces(const SceneDescription& scene, std::size_t i, Model& model);

}  // namespace stagger::scene_model
