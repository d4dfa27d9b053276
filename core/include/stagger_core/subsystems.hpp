// A scene split into subsystems (docs/scaling.md "Subsystems"): each subsystem's bodies are integrated
// by a dynamics module of their own, which knows only their M and Q; the constraint module keeps every
// row. This is where a subsystem's own scene and the place of its coordinates in the whole q come from.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "stagger_core/description.hpp"
#include "stagger_core/model.hpp"

namespace stagger::scene_model {

/// Which subsystem each body belongs to.
struct Partition {
  std::vector<std::string> names;  // in the order of their first body
  std::vector<int> of_body;        // per body of the scene: its index into names
  bool split() const { return names.size() > 1; }
};

/// `even` 0: the bodies' own `subsystem` fields (none named: one subsystem ""). `even` 1: one subsystem
/// "" whatever the fields say (the whole scene in one dynamics module). `even` K > 1 (a scene whose
/// bodies name none): K consecutive groups of bodies, as equal in size as can be, named "1", "2", ...
/// Throws SceneError naming the field: some bodies name a subsystem and others do not, K > 1 on a scene
/// whose bodies name their own, K above the number of bodies.
Partition partition(const SceneDescription& scene, int even);

/// The scene of subsystem `index` of `p`: its bodies in the scene's order, the forces on them alone
/// (gravity in every subsystem), the solver block; no constraints (the constraint module's), no events,
/// no assemble (the coordinator sends the consistent initial state). A force whose bodies lie in two
/// subsystems is in none of them (interface_scene). Its events are decided by the coordinator, which names
/// those fired to each module (Predict.fired): the module applies their changes of its own forces.
SceneDescription subsystem_scene(const SceneDescription& scene, const Partition& p, int index);

/// The forces between subsystems (a spring from one subsystem's body to another's) on the scene's bodies,
/// nothing else: the coordinator evaluates them at each pass point (docs/scaling.md "Forces between
/// subsystems"). No forces: a split without interface forces.
SceneDescription interface_scene(const SceneDescription& scene, const Partition& p);

/// Where a subsystem's coordinates and velocities sit in the whole scene's q and v (by their names,
/// which are unique): part's q_i is whole's q[q[i]], its v_i is v[v[i]].
struct SubsystemIndex {
  std::vector<int> q, v;
};
SubsystemIndex subsystem_index(const Model& whole, const Model& part);

/// x[at[0]], x[at[1]], ...: a subsystem's part of a whole vector (into `out`, its storage reused).
inline void gather_into(const Eigen::VectorXd& x, const std::vector<int>& at, Eigen::VectorXd& out) {
  out.resize(static_cast<Eigen::Index>(at.size()));
  for (std::size_t i = 0; i < at.size(); ++i) out[static_cast<Eigen::Index>(i)] = x[at[i]];
}
inline Eigen::VectorXd gather(const Eigen::VectorXd& x, const std::vector<int>& at) {
  Eigen::VectorXd out;
  gather_into(x, at, out);
  return out;
}
/// x[at[i]] = part[i]: a subsystem's part written into the whole vector.
inline void scatter(const Eigen::VectorXd& part, const std::vector<int>& at, Eigen::VectorXd& x) {
  for (std::size_t i = 0; i < at.size(); ++i) x[at[i]] = part[static_cast<Eigen::Index>(i)];
}

}  // namespace stagger::scene_model
