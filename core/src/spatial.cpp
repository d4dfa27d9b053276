// Spatial scenes (docs/method.md 2.3, decision 38): rigid bodies with a unit quaternion for their
// orientation and the angular velocity about their principal axes for its rate, so that M stays the
// constant diagonal diag(m, m, m, J1, J2, J3) and everything the solvers do with M^-1 is unchanged.
//   q of a body: (x, y, z, e0, e1, e2, e3),  v: (vx, vy, vz, w1, w2, w3)
//   R = R(e) V (world <- principal frame; V: body <- principal),  de/dt = e * (0, V w) / 2
//   point l (principal frame, from the centre of mass): p = x + R l,  dp/dt = xd + R (w x l),
//   d2p/dt2 = xdd + R (wd x l) + R (w x (w x l)):  J = [I, -R [l]x],  Jdot v = R (w x (w x l))
//   Euler's equations: J wd = tau - w x (J w): the gyroscopic moment is part of Q.
// The configuration moves on the rotation group: q (+) d multiplies e by exp(V d_w / 2) (a quaternion),
// so |e| = 1 to rounding at every step (normalized after each product).
#include <cmath>
#include <string>
#include <tuple>
#include <utility>
#include <variant>

#include <Eigen/Geometry>

#include "elements.hpp"
#include "stagger_core/model.hpp"

namespace stagger::scene_model {

namespace {

Eigen::Quaterniond quaternion_at(const Eigen::VectorXd& q, int i) { return {q[i], q[i + 1], q[i + 2], q[i + 3]}; }

void put_quaternion(const Eigen::Quaterniond& e, int i, Eigen::VectorXd& q) {
  q[i] = e.w();
  q[i + 1] = e.x();
  q[i + 2] = e.y();
  q[i + 3] = e.z();
}

// exp of the rotation vector phi (rad) as a unit quaternion: (cos(|phi|/2), sin(|phi|/2) phi/|phi|).
Eigen::Quaterniond exp_rotation(const Eigen::Vector3d& phi) {
  const double angle = phi.norm();
  const double half = 0.5 * angle;
  const double s = angle < 1e-6 ? 0.5 - angle * angle / 48.0 : std::sin(half) / angle;
  return {std::cos(half), s * phi.x(), s * phi.y(), s * phi.z()};
}

// The rotation vector of a unit quaternion (the shorter way round).
Eigen::Vector3d log_rotation(Eigen::Quaterniond e) {
  if (e.w() < 0.0) e.coeffs() = -e.coeffs();
  const Eigen::Vector3d u = e.vec();
  const double s = u.norm();
  if (s < 1e-12) return 2.0 * u / e.w();
  return (2.0 * std::atan2(s, e.w()) / s) * u;
}

const BodyInfo* rigid_body(const Layout& layout, int body) {
  if (body < 0) return nullptr;
  return &layout.bodies[static_cast<std::size_t>(body)];
}

}  // namespace

// ---- the layout's 3-D point kinematics ----

PointSpec3 Layout::point3(const desc::PointRef& ref, const FieldPath& path) const {
  PointSpec3 spec;
  const bool ground = ref.body.empty() || ref.body == "ground";
  if (ground) {
    if (!ref.point.empty()) {
      throw SceneError(path.child("point"), "the ground has no named points; give its world point in 'at'");
    }
    if (ref.at_t) {
      if (ref.at) throw SceneError(path.child("at_t"), "give 'at' (a fixed point) or 'at_t' (a moving one), not both");
      const FieldPath p = path.child("at_t");
      PointPath path_t{parse_expression(ref.at_t->x, p.child("x")), parse_expression(ref.at_t->y, p.child("y")),
                       parse_expression(ref.at_t->z, p.child("z"))};
      if (!path_t.depends_on_t()) {  // a path that stands still is a fixed point
        spec.local = path_t.eval3(0.0).col(0);
        return spec;
      }
      spec.path = std::make_shared<const PointPath>(std::move(path_t));
      return spec;
    }
    const desc::Vec2 at = ref.at.value_or(desc::Vec2{});
    spec.local = {at.x, at.y, at.z};
    if (!spec.local.allFinite()) throw SceneError(path.child("at"), "must be finite");
    return spec;
  }
  if (ref.at_t) {
    throw SceneError(path.child("at_t"), "'at_t' is for ground points; on body '" + ref.body + "' name one of its points");
  }
  spec.body = find_body(ref.body);
  if (spec.body < 0) throw SceneError(path.child("body"), "unknown body '" + ref.body + "'");
  if (ref.at) {
    throw SceneError(path.child("at"), "'at' is for ground points; on body '" + ref.body + "' name one of its points");
  }
  if (ref.point.empty()) return spec;  // the centre of mass
  const auto& points = bodies[static_cast<std::size_t>(spec.body)].points3;
  const auto it = points.find(ref.point);
  if (it == points.end()) throw SceneError(path.child("point"), "body '" + ref.body + "' has no point '" + ref.point + "'");
  spec.local = it->second;
  return spec;
}

Eigen::Matrix3d Layout::rotation(int body, const Eigen::VectorXd& q) const {
  const BodyInfo* b = rigid_body(*this, body);
  if (b == nullptr) return Eigen::Matrix3d::Identity();
  return quaternion_at(q, b->offset + 3).toRotationMatrix() * b->principal;
}

Eigen::Vector3d Layout::position3(const PointSpec3& p, const Eigen::VectorXd& q, double t) const {
  return position3(p, q, rotation(p.body, q), t);
}

Eigen::Vector3d Layout::position3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::Matrix3d& R, double t) const {
  const BodyInfo* b = rigid_body(*this, p.body);
  if (b == nullptr) return p.moving() ? Eigen::Vector3d(p.path->eval3(t).col(0)) : p.local;
  return q.segment<3>(b->offset) + R * p.local;
}

Eigen::Vector3d Layout::velocity3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const {
  return velocity3(p, v, rotation(p.body, q), t);
}

Eigen::Vector3d Layout::velocity3(const PointSpec3& p, const Eigen::VectorXd& v, const Eigen::Matrix3d& R, double t) const {
  const BodyInfo* b = rigid_body(*this, p.body);
  if (b == nullptr) return rate3(p, t);
  const Eigen::Vector3d w = v.segment<3>(b->voffset + 3);
  return v.segment<3>(b->voffset) + R * w.cross(p.local);
}

Eigen::Vector3d Layout::rate3(const PointSpec3& p, double t) const {
  if (p.body >= 0 || !p.moving()) return Eigen::Vector3d::Zero();
  return p.path->eval3(t).col(1);
}

Eigen::Vector3d Layout::bias3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const {
  return bias3(p, v, rotation(p.body, q), t);
}

Eigen::Vector3d Layout::bias3(const PointSpec3& p, const Eigen::VectorXd& v, const Eigen::Matrix3d& R, double t) const {
  const BodyInfo* b = rigid_body(*this, p.body);
  if (b == nullptr) return p.moving() ? Eigen::Vector3d(p.path->eval3(t).col(2)) : Eigen::Vector3d::Zero();
  const Eigen::Vector3d w = v.segment<3>(b->voffset + 3);
  return R * w.cross(w.cross(p.local));
}

void Layout::add_jacobian3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::Vector3d& weight,
                           JacobianSink& out, int row) const {
  const BodyInfo* b = rigid_body(*this, p.body);
  if (b == nullptr) return;
  // weight^T (-R [l]x) = (l x (R^T weight))^T
  const Eigen::Vector3d turn = p.local.cross(rotation(p.body, q).transpose() * weight);
  for (int k = 0; k < 3; ++k) {
    out.add(row, b->voffset + k, weight[k]);
    out.add(row, b->voffset + 3 + k, turn[k]);
  }
}

void Layout::add_force3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::Vector3d& force,
                        Eigen::Ref<Eigen::VectorXd> Q) const {
  const BodyInfo* b = rigid_body(*this, p.body);
  if (b == nullptr) return;
  Q.segment<3>(b->voffset) += force;
  Q.segment<3>(b->voffset + 3) += p.local.cross(rotation(p.body, q).transpose() * force);
}

Eigen::Vector3d Layout::angular_velocity(int body, const Eigen::VectorXd& q, const Eigen::VectorXd& v) const {
  const BodyInfo* b = rigid_body(*this, body);
  if (b == nullptr) return Eigen::Vector3d::Zero();
  return rotation(body, q) * v.segment<3>(b->voffset + 3);
}

Eigen::Vector3d Model::angular_velocity(const std::string& body, const Eigen::VectorXd& q, const Eigen::VectorXd& v) const {
  const Layout& layout = *elements_->layout;
  const int b = layout.find_body(body);
  if (b < 0 || layout.bodies[static_cast<std::size_t>(b)].kind != BodyKind::rigid) {
    throw SceneError(FieldPath{}, "no rigid body named '" + body + "'");
  }
  require_state("Model::angular_velocity", q);
  require_velocity("Model::angular_velocity", v);
  return layout.angular_velocity(b, q, v);
}

// ---- the model's configuration space ----

bool Model::spatial() const { return elements_->layout->spatial; }

void Model::integrate(const Eigen::VectorXd& q, const Eigen::VectorXd& d, Eigen::VectorXd& out) const {
  const Layout& layout = *elements_->layout;
  if (!layout.spatial) {
    out = q + d;
    return;
  }
  require_state("Model::integrate", q);
  require_velocity("Model::integrate", d);
  if (&out != &q) out = q;
  for (const BodyInfo& b : layout.bodies) {
    out.segment<3>(b.offset) += d.segment<3>(b.voffset);
    const Eigen::Quaterniond e = quaternion_at(q, b.offset + 3);
    const Eigen::Vector3d turn = b.principal * d.segment<3>(b.voffset + 3);
    put_quaternion((e * exp_rotation(turn)).normalized(), b.offset + 3, out);
  }
}

Eigen::VectorXd Model::difference(const Eigen::VectorXd& q1, const Eigen::VectorXd& q0) const {
  const Layout& layout = *elements_->layout;
  if (!layout.spatial) return q1 - q0;
  require_state("Model::difference", q1);
  require_state("Model::difference", q0);
  Eigen::VectorXd d(n_);
  for (const BodyInfo& b : layout.bodies) {
    d.segment<3>(b.voffset) = q1.segment<3>(b.offset) - q0.segment<3>(b.offset);
    const Eigen::Quaterniond rel = quaternion_at(q0, b.offset + 3).conjugate() * quaternion_at(q1, b.offset + 3);
    d.segment<3>(b.voffset + 3) = b.principal.transpose() * log_rotation(rel);
  }
  return d;
}

Eigen::VectorXd Model::coordinate_rate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) const {
  const Layout& layout = *elements_->layout;
  if (!layout.spatial) return v;
  require_state("Model::coordinate_rate", q);
  require_velocity("Model::coordinate_rate", v);
  Eigen::VectorXd qd(nq_);
  for (const BodyInfo& b : layout.bodies) {
    qd.segment<3>(b.offset) = v.segment<3>(b.voffset);
    const Eigen::Vector3d w = b.principal * v.segment<3>(b.voffset + 3);
    const Eigen::Quaterniond rate = quaternion_at(q, b.offset + 3) * Eigen::Quaterniond(0.0, w.x(), w.y(), w.z());
    put_quaternion(Eigen::Quaterniond(rate.coeffs() * 0.5), b.offset + 3, qd);
  }
  return qd;
}

int Model::velocity_coordinate(int i) const {
  const Layout& layout = *elements_->layout;
  if (!layout.spatial) return i;
  const int body = i / 6, k = i % 6;
  return k < 3 ? layout.bodies[static_cast<std::size_t>(body)].offset + k : -1;
}

void Model::normalize(Eigen::VectorXd& q) const {
  const Layout& layout = *elements_->layout;
  if (!layout.spatial) return;
  require_state("Model::normalize", q);
  for (const BodyInfo& b : layout.bodies) q.segment<4>(b.offset + 3).normalize();
}

void Model::add_gyroscopic(const Eigen::VectorXd& v, Eigen::VectorXd& Q) const {
  for (const BodyInfo& b : elements_->layout->bodies) {
    const Eigen::Vector3d w = v.segment<3>(b.voffset + 3);
    Q.segment<3>(b.voffset + 3) -= w.cross(b.principal_inertia.cwiseProduct(w));
  }
}

void Model::rigid_body_state(const desc::Body& body, const BodyInfo& info, const FieldPath& path, Elements& e) {
  const auto& rigid = std::get<desc::RigidBody>(body.kind);
  const FieldPath rp = path.child("rigid");
  if (!body.initial_position.empty()) {
    throw SceneError(path.child("initial_position"), "a rigid body's initial state is rigid.position and rigid.orientation");
  }
  if (!body.initial_velocity.empty()) {
    throw SceneError(path.child("initial_velocity"), "a rigid body's initial state is rigid.velocity and rigid.angular_velocity");
  }
  auto names = [&](const std::vector<std::string>& given, const std::vector<const char*>& base, const char* field,
                   std::vector<std::string>& out) {
    if (!given.empty() && given.size() != base.size()) {
      throw SceneError(path.child(field), "body '" + info.name + "' has " + std::to_string(base.size()) + " " +
                                              (base.size() == 7 ? "coordinates" : "velocities") + ", got " +
                                              std::to_string(given.size()) + " entries");
    }
    for (std::size_t k = 0; k < base.size(); ++k) out.push_back(given.empty() ? info.name + "." + base[k] : given[k]);
  };
  names(body.coordinate_names, {"x", "y", "z", "e0", "e1", "e2", "e3"}, "coordinate_names", e.coordinate_names);
  names(body.velocity_names, {"vx", "vy", "vz", "w1", "w2", "w3"}, "velocity_names", e.velocity_names);
  for (int k = 0; k < 3; ++k) {
    e.mass[info.voffset + k] = info.mass;
    e.mass[info.voffset + 3 + k] = info.principal_inertia[k];
  }
  auto vec3 = [&](const desc::Vec2& v, const char* field) {
    const Eigen::Vector3d out(v.x, v.y, v.z);
    if (!out.allFinite()) throw SceneError(rp.child(field), "must be finite");
    return out;
  };
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
  if (rigid.orientation && rigid.axis_angle) {
    throw SceneError(rp.child("axis_angle"), "give the orientation as a quaternion or as an axis and angle, not both");
  }
  if (rigid.orientation) {
    const desc::Quaternion& o = *rigid.orientation;
    orientation = Eigen::Quaterniond(o.w, o.x, o.y, o.z);
    const double norm = orientation.norm();
    if (!std::isfinite(norm) || !(norm > 0.0)) throw SceneError(rp.child("orientation"), "must be finite and not all zero");
    orientation.normalize();
  } else if (rigid.axis_angle) {
    const Eigen::Vector3d axis = vec3(rigid.axis_angle->axis, "axis_angle");
    if (!(axis.norm() > 0.0)) throw SceneError(rp.child("axis_angle").child("axis"), "must not be zero");
    if (!std::isfinite(rigid.axis_angle->angle)) throw SceneError(rp.child("axis_angle").child("angle"), "must be finite");
    orientation = Eigen::Quaterniond(Eigen::AngleAxisd(rigid.axis_angle->angle, axis.normalized()));
  }
  e.initial_q.segment<3>(info.offset) = vec3(rigid.position, "position");
  put_quaternion(orientation, info.offset + 3, e.initial_q);
  e.initial_v.segment<3>(info.voffset) = vec3(rigid.velocity, "velocity");
  e.initial_v.segment<3>(info.voffset + 3) = info.principal.transpose() * vec3(rigid.angular_velocity, "angular_velocity");
}

}  // namespace stagger::scene_model
