// Subsystems: see stagger_core/subsystems.hpp and docs/scaling.md "Subsystems".
#include "stagger_core/subsystems.hpp"

#include <algorithm>
#include <unordered_map>

#include "stagger_core/scene_error.hpp"

namespace stagger::scene_model {

namespace {

FieldPath at(const char* field, std::size_t i) { return FieldPath{}.child(field, static_cast<int>(i)); }

bool ground(const std::string& body) { return body.empty() || body == "ground"; }

// The bodies a force acts on (the ground not counted); gravity: none named, it acts on every body.
std::vector<std::string> force_bodies(const desc::Force& f) {
  struct Visit {
    std::vector<std::string> operator()(const std::monostate&) const { return {}; }
    std::vector<std::string> operator()(const desc::Gravity&) const { return {}; }
    std::vector<std::string> operator()(const desc::PointForce& x) const { return {x.point.body}; }
    std::vector<std::string> operator()(const desc::Torque& x) const { return {x.body}; }
    std::vector<std::string> operator()(const desc::Spring& x) const { return {x.a.body, x.b.body}; }
    std::vector<std::string> operator()(const desc::TorsionalSpring& x) const { return {x.body_a, x.body_b}; }
    std::vector<std::string> operator()(const desc::RotationalSpring& x) const { return {x.body_a, x.body_b}; }
  };
  std::vector<std::string> bodies = std::visit(Visit{}, f.kind);
  bodies.erase(std::remove_if(bodies.begin(), bodies.end(), ground), bodies.end());
  return bodies;
}

constexpr int kEverySubsystem = -1;     // gravity, and forces on the ground alone
constexpr int kBetweenSubsystems = -2;  // bodies of two subsystems or more

// The subsystem force i acts in (its bodies'), or one of the two above.
int force_subsystem(const SceneDescription& scene, const Partition& p, const std::unordered_map<std::string, int>& subsystem_of,
                    std::size_t i) {
  int where = kEverySubsystem;
  for (const std::string& body : force_bodies(scene.forces[i])) {
    const auto it = subsystem_of.find(body);
    if (it == subsystem_of.end()) continue;  // an unknown body: the model names it
    if (where >= 0 && it->second != where) return p.split() ? kBetweenSubsystems : where;
    where = it->second;
  }
  return where;
}

}  // namespace

Partition partition(const SceneDescription& scene, int even) {
  Partition p;
  const std::size_t count = scene.bodies.size();
  std::size_t named = 0;
  for (const desc::Body& b : scene.bodies) named += b.subsystem.empty() ? 0 : 1;
  p.of_body.resize(count, 0);
  if (even == 1 || (even == 0 && named == 0)) {  // one dynamics module for the whole scene
    p.names.push_back("");
    return p;
  }
  if (even > 1) {
    if (named != 0) {
      throw SceneError(at("bodies", 0).child("subsystem"), "--subsystems " + std::to_string(even) +
                                                               " splits a scene whose bodies name no subsystem; this one's do "
                                                               "(--subsystems 1: the whole scene in one dynamics module)");
    }
    if (static_cast<std::size_t>(even) > count) {
      throw SceneError(FieldPath{}.child("bodies"), "--subsystems " + std::to_string(even) + ": the scene has only " +
                                                         std::to_string(count) + " bodies");
    }
    for (int s = 0; s < even; ++s) p.names.push_back(std::to_string(s + 1));
    // Body i goes to group floor(i K / N): the groups differ in size by one at most.
    for (std::size_t i = 0; i < count; ++i) p.of_body[i] = static_cast<int>(i * static_cast<std::size_t>(even) / count);
    return p;
  }
  if (named != count) {
    for (std::size_t i = 0; i < count; ++i) {
      if (scene.bodies[i].subsystem.empty()) {
        throw SceneError(at("bodies", i).child("subsystem"),
                         "body '" + scene.bodies[i].name + "' names no subsystem, other bodies do: every body names one, or none");
      }
    }
  }
  std::unordered_map<std::string, int> index;
  for (std::size_t i = 0; i < count; ++i) {
    const auto [it, fresh] = index.emplace(scene.bodies[i].subsystem, static_cast<int>(p.names.size()));
    if (fresh) p.names.push_back(scene.bodies[i].subsystem);
    p.of_body[i] = it->second;
  }
  return p;
}

SceneDescription subsystem_scene(const SceneDescription& scene, const Partition& p, int index) {
  std::unordered_map<std::string, int> subsystem_of;
  for (std::size_t i = 0; i < scene.bodies.size(); ++i) subsystem_of[scene.bodies[i].name] = p.of_body[i];
  SceneDescription out;
  out.name = scene.name + (p.names[static_cast<std::size_t>(index)].empty() ? "" : "/" + p.names[static_cast<std::size_t>(index)]);
  out.description = scene.description;
  out.solver = scene.solver;
  for (std::size_t i = 0; i < scene.bodies.size(); ++i) {
    if (p.of_body[i] == index) out.bodies.push_back(scene.bodies[i]);
  }
  for (std::size_t i = 0; i < scene.forces.size(); ++i) {
    const int where = force_subsystem(scene, p, subsystem_of, i);
    if (where == index || where == kEverySubsystem) out.forces.push_back(scene.forces[i]);
  }
  return out;
}

SceneDescription interface_scene(const SceneDescription& scene, const Partition& p) {
  std::unordered_map<std::string, int> subsystem_of;
  for (std::size_t i = 0; i < scene.bodies.size(); ++i) subsystem_of[scene.bodies[i].name] = p.of_body[i];
  SceneDescription out;
  out.name = scene.name + "/interface";
  out.solver = scene.solver;
  out.bodies = scene.bodies;
  for (std::size_t i = 0; i < scene.forces.size(); ++i) {
    if (force_subsystem(scene, p, subsystem_of, i) == kBetweenSubsystems) out.forces.push_back(scene.forces[i]);
  }
  return out;
}

SubsystemIndex subsystem_index(const Model& whole, const Model& part) {
  const auto place = [](const std::vector<std::string>& all, const std::vector<std::string>& some, const char* what) {
    std::unordered_map<std::string, int> of;
    for (std::size_t i = 0; i < all.size(); ++i) of.emplace(all[i], static_cast<int>(i));
    std::vector<int> out;
    out.reserve(some.size());
    for (const std::string& name : some) {
      const auto it = of.find(name);
      if (it == of.end()) throw SceneError(FieldPath{}, std::string("the subsystem's ") + what + " '" + name + "' is not the scene's");
      out.push_back(it->second);
    }
    return out;
  };
  return SubsystemIndex{place(whole.coordinate_names(), part.coordinate_names(), "coordinate"),
                        place(whole.velocity_names(), part.velocity_names(), "velocity")};
}

}  // namespace stagger::scene_model
