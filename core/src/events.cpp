#include "stagger_core/events.hpp"

#include "stagger_core/hermite.hpp"

namespace stagger::scene_model {

std::string event_name(const SceneDescription& scene, std::size_t i) {
  const std::string& name = scene.events.at(i).name;
  return name.empty() ? "event" + std::to_string(i) : name;
}

int find_event(const SceneDescription& scene, const std::string& name) {
  for (std::size_t i = 0; i < scene.events.size(); ++i) {
    if (event_name(scene, i) == name) return static_cast<int>(i);
  }
  return -1;
}

void apply_event_forces(const SceneDescription& scene, std::size_t i, Model& model) {
  const desc::Event& e = scene.events.at(i);
  std::vector<std::string> add, remove;
  for (const std::string& force : e.add_forces) if (model.has_force(force)) add.push_back(force);
  for (const std::string& force : e.remove_forces) if (model.has_force(force)) remove.push_back(force);
  model.set_active(model.changed({}, {}, add, remove));
}

EventMonitor::EventMonitor(const SceneDescription& scene, const Model& model) {
  for (int i = 0; i < static_cast<int>(scene.events.size()); ++i) {
    const desc::Event& e = scene.events[static_cast<std::size_t>(i)];
    const FieldPath path = FieldPath{}.child("events", i);
    if (!e.when_angle_crosses) throw SceneError(path, "event '" + e.name + "' has no trigger (when_angle_crosses)");
    Entry entry;
    entry.name = event_name(scene, static_cast<std::size_t>(i));
    const FieldPath trig = path.child("when_angle_crosses");
    entry.ia = model.angle_coordinate(e.when_angle_crosses->body_a, trig.child("body_a"));
    entry.ib = model.angle_coordinate(e.when_angle_crosses->body_b, trig.child("body_b"));
    if (entry.ia == entry.ib) throw SceneError(trig.child("body_b"), "body_a and body_b are the same");
    entry.value = e.when_angle_crosses->value;
    auto names = [&](const std::vector<std::string>& list, const char* field, bool constraint) {
      std::vector<std::string> out;
      for (int k = 0; k < static_cast<int>(list.size()); ++k) {
        const std::string& name = list[static_cast<std::size_t>(k)];
        const bool known = constraint ? model.has_constraint(name) : model.has_force(name);
        if (!known) {
          throw SceneError(path.child(field, k), std::string("no ") + (constraint ? "constraint" : "force") +
                                                     " named '" + name + "'");
        }
        out.push_back(name);
      }
      return out;
    };
    entry.add_constraints = names(e.add_constraints, "add_constraints", true);
    entry.release_constraints = names(e.release_constraints, "release_constraints", true);
    entry.add_forces = names(e.add_forces, "add_forces", false);
    entry.remove_forces = names(e.remove_forces, "remove_forces", false);
    events_.push_back(std::move(entry));
  }
}

std::vector<std::string> EventMonitor::update(const Eigen::VectorXd& q_prev, const Eigen::VectorXd& q, Model& model) {
  std::vector<std::string> fired;
  for (Entry& e : events_) {
    if (e.fired) continue;
    const double before = residual(e, q_prev), after = residual(e, q);
    if ((before > 0.0 && after <= 0.0) || (before < 0.0 && after >= 0.0)) {
      e.fired = true;
      model.set_active(model.changed(e.add_constraints, e.release_constraints, e.add_forces, e.remove_forces));
      fired.push_back(e.name);
    }
  }
  return fired;
}

double EventMonitor::first_crossing(const Eigen::VectorXd& q0, const Eigen::VectorXd& v0, const Eigen::VectorXd& q1,
                                    const Eigen::VectorXd& v1, double h, const Eigen::VectorXd* a0,
                                    const Eigen::VectorXd* a1) const {
  double first = -1.0;
  const bool quintic = a0 != nullptr && a1 != nullptr;
  for (const Entry& e : events_) {
    if (e.fired) continue;
    const double r0 = residual(e, q0), r1 = residual(e, q1), d0 = h * relative(e, v0), d1 = h * relative(e, v1);
    const double c0 = quintic ? h * h * relative(e, *a0) : 0.0, c1 = quintic ? h * h * relative(e, *a1) : 0.0;
    if (r0 == 0.0) continue;  // update() fires only on leaving a nonzero sign
    // r(s) = h00 r0 + h10 d0 + h01 r1 + h11 d1 (cubic Hermite, s in [0, 1]); or the quintic with c0, c1.
    auto r = [&](double x) {
      if (quintic) {
        const core::QuinticHermite w(x);
        return w.p0 * r0 + w.p1 * r1 + w.m0 * d0 + w.m1 * d1 + w.c0 * c0 + w.c1 * c1;
      }
      const double h00 = (2 * x - 3) * x * x + 1, h10 = ((x - 2) * x + 1) * x, h01 = (3 - 2 * x) * x * x, h11 = (x - 1) * x * x;
      return h00 * r0 + h10 * d0 + h01 * r1 + h11 * d1;
    };
    auto left = [&](double x) { return r0 > 0.0 ? r(x) <= 0.0 : r(x) >= 0.0; };
    constexpr int kScan = 32;
    double lo = 0.0, hi = -1.0;
    for (int j = 1; j <= kScan; ++j) {
      const double x = static_cast<double>(j) / kScan;
      if (left(x)) {
        hi = x;
        break;
      }
      lo = x;
    }
    if (hi < 0.0) continue;
    while (hi - lo > 1e-14) {
      const double mid = 0.5 * (lo + hi);
      (left(mid) ? hi : lo) = mid;
    }
    if (first < 0.0 || hi < first) first = hi;
  }
  return first;
}

std::vector<bool> EventMonitor::fired() const {
  std::vector<bool> out;
  for (const Entry& e : events_) out.push_back(e.fired);
  return out;
}

void EventMonitor::restore(const std::vector<bool>& fired, Model& model) {
  if (fired.size() != events_.size()) {
    throw std::invalid_argument("EventMonitor::restore: " + std::to_string(fired.size()) + " flags, expected " +
                                std::to_string(events_.size()));
  }
  for (std::size_t i = 0; i < events_.size(); ++i) {
    Entry& e = events_[i];
    e.fired = fired[i];
    if (e.fired) model.set_active(model.changed(e.add_constraints, e.release_constraints, e.add_forces, e.remove_forces));
  }
}

std::vector<int> row_map(const std::vector<int>& before, const std::vector<int>& after) {
  std::vector<int> map(after.size(), -1);
  for (std::size_t i = 0; i < map.size(); ++i) {
    for (std::size_t j = 0; j < before.size(); ++j) {
      if (before[j] == after[i]) map[i] = static_cast<int>(j);
    }
  }
  return map;
}

std::vector<int> row_map(const Model& before, const Model& after) {
  return row_map(before.active_row_ids(), after.active_row_ids());
}

}  // namespace stagger::scene_model
