#include <cmath>
#include <utility>

#include "elements.hpp"

namespace stagger::scene_model {

namespace {
bool is_ground(const std::string& body) { return body.empty() || body == "ground"; }

// Rotation of a body-frame vector by angle th, and its derivative with respect to th.
Eigen::Vector2d rotate(double th, const Eigen::Vector2d& l) {
  const double c = std::cos(th), s = std::sin(th);
  return {c * l.x() - s * l.y(), s * l.x() + c * l.y()};
}
Eigen::Vector2d rotate_d(double th, const Eigen::Vector2d& l) {
  const double c = std::cos(th), s = std::sin(th);
  return {-s * l.x() - c * l.y(), c * l.x() - s * l.y()};
}
}  // namespace

int Layout::find_body(const std::string& name) const {
  const auto it = body_index.find(name);
  return it == body_index.end() ? -1 : it->second;
}

PointSpec Layout::point(const desc::PointRef& ref, const FieldPath& path) const {
  PointSpec spec;
  if (is_ground(ref.body)) {
    if (!ref.point.empty()) {
      throw SceneError(path.child("point"), "the ground has no named points; give its world point in 'at'");
    }
    if (ref.at_t) {
      if (ref.at) throw SceneError(path.child("at_t"), "give 'at' (a fixed point) or 'at_t' (a moving one), not both");
      const FieldPath p = path.child("at_t");
      if (!ref.at_t->z.empty()) throw SceneError(p.child("z"), "z is for spatial scenes (rigid bodies); this scene is planar");
      PointPath path_t{parse_expression(ref.at_t->x, p.child("x")), parse_expression(ref.at_t->y, p.child("y")),
                       parse_expression("", p.child("z"))};
      if (!path_t.x.depends_on_t() && !path_t.y.depends_on_t()) {  // a path that stands still is a fixed point
        spec.local = path_t.eval(0.0).col(0);
        return spec;
      }
      spec.path = std::make_shared<const PointPath>(std::move(path_t));
      return spec;
    }
    const desc::Vec2 at = ref.at.value_or(desc::Vec2{});
    if (at.z != 0.0) throw SceneError(path.child("at").child("z"), "z is for spatial scenes (rigid bodies); this scene is planar");
    spec.local = {at.x, at.y};
    return spec;
  }
  spec.body = find_body(ref.body);
  if (spec.body < 0) throw SceneError(path.child("body"), "unknown body '" + ref.body + "'");
  if (ref.at) {
    throw SceneError(path.child("at"), "'at' is for ground points; on body '" + ref.body +
                                           "' name one of its points");
  }
  if (ref.at_t) {
    throw SceneError(path.child("at_t"), "'at_t' is for ground points; on body '" + ref.body +
                                             "' name one of its points");
  }
  if (ref.point.empty()) return spec;
  const auto& points = bodies[spec.body].points;
  const auto it = points.find(ref.point);
  if (it == points.end()) {
    throw SceneError(path.child("point"), "body '" + ref.body + "' has no point '" + ref.point + "'");
  }
  spec.local = it->second;
  return spec;
}

int Layout::angle_index(const std::string& body, const FieldPath& path) const {
  if (is_ground(body)) return -1;
  const int b = find_body(body);
  if (b < 0) throw SceneError(path, "unknown body '" + body + "'");
  const BodyInfo& info = bodies[b];
  if (info.kind == BodyKind::particle) {
    throw SceneError(path, "body '" + body + "' is a particle and has no angle");
  }
  if (info.kind == BodyKind::rigid) {
    throw SceneError(path, "body '" + body + "' is a rigid (spatial) body: it has no single angle");
  }
  return info.ith;
}

Eigen::Vector2d Layout::position(const PointSpec& p, const Eigen::VectorXd& q, double t) const {
  if (p.body < 0) return p.moving() ? Eigen::Vector2d(p.path->eval(t).col(0)) : p.local;
  const BodyInfo& b = bodies[p.body];
  switch (b.kind) {
    case BodyKind::particle: return {q[b.ix], q[b.iy]};
    case BodyKind::rotor: return b.pivot + rotate(q[b.ith], p.local);
    case BodyKind::planar:
      return Eigen::Vector2d(q[b.ix], q[b.iy]) + rotate(q[b.ith], p.local);
    case BodyKind::rigid: break;  // spatial scenes use the 3-D kinematics (spatial.cpp)
  }
  return p.local;
}

Eigen::Vector2d Layout::rate(const PointSpec& p, double t) const {
  if (p.body < 0 && p.moving()) return p.path->eval(t).col(1);
  return Eigen::Vector2d::Zero();
}

Eigen::Vector2d Layout::velocity(const PointSpec& p, const Eigen::VectorXd& q,
                                 const Eigen::VectorXd& v, double t) const {
  if (p.body < 0) return rate(p, t);
  const BodyInfo& b = bodies[p.body];
  switch (b.kind) {
    case BodyKind::particle: return {v[b.ix], v[b.iy]};
    case BodyKind::rotor: return rotate_d(q[b.ith], p.local) * v[b.ith];
    case BodyKind::planar:
      return Eigen::Vector2d(v[b.ix], v[b.iy]) +
             rotate_d(q[b.ith], p.local) * v[b.ith];
    case BodyKind::rigid: break;
  }
  return Eigen::Vector2d::Zero();
}

Eigen::Vector2d Layout::bias(const PointSpec& p, const Eigen::VectorXd& q,
                             const Eigen::VectorXd& v, double t) const {
  if (p.body < 0) return p.moving() ? Eigen::Vector2d(p.path->eval(t).col(2)) : Eigen::Vector2d::Zero();
  const BodyInfo& b = bodies[p.body];
  switch (b.kind) {
    case BodyKind::particle: return Eigen::Vector2d::Zero();
    case BodyKind::rotor: {
      const double w = v[b.ith];
      return -rotate(q[b.ith], p.local) * w * w;
    }
    case BodyKind::planar: {
      const double w = v[b.ith];
      return -rotate(q[b.ith], p.local) * w * w;
    }
    case BodyKind::rigid: break;
  }
  return Eigen::Vector2d::Zero();
}

void Layout::add_jacobian(const PointSpec& p, const Eigen::VectorXd& q, const Eigen::Vector2d& weight,
                          JacobianSink& out, int row) const {
  if (p.body < 0) return;
  const BodyInfo& b = bodies[p.body];
  switch (b.kind) {
    case BodyKind::particle:
      out.add(row, b.ix, weight.x());
      out.add(row, b.iy, weight.y());
      return;
    case BodyKind::rotor: out.add(row, b.ith, weight.dot(rotate_d(q[b.ith], p.local))); return;
    case BodyKind::planar:
      out.add(row, b.ix, weight.x());
      out.add(row, b.iy, weight.y());
      out.add(row, b.ith, weight.dot(rotate_d(q[b.ith], p.local)));
      return;
    case BodyKind::rigid: return;
  }
}

void Layout::add_force(const PointSpec& p, const Eigen::VectorXd& q, const Eigen::Vector2d& force,
                       Eigen::Ref<Eigen::VectorXd> Q) const {
  if (p.body < 0) return;
  const BodyInfo& b = bodies[p.body];
  if (b.kind != BodyKind::rotor) {
    Q[b.ix] += force.x();
    Q[b.iy] += force.y();
  }
  if (b.kind != BodyKind::particle) Q[b.ith] += force.dot(rotate_d(q[b.ith], p.local));
}

}  // namespace stagger::scene_model
