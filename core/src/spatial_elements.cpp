// The elements of a spatial scene (docs/method.md 1.2): joints made of three kinds of rows, a relative
// rotation angle for drivers and rotational springs, and the spatial forces. Every vector of a body is kept in
// its principal frame (R = R(e) V, spatial.cpp); the ground's in the world frame. Each element's Phi, B and g
// are checked against central differences on the configuration space (tests/unit/core/spatial_test.cpp).
#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <tuple>
#include <utility>
#include <variant>

#include <Eigen/Geometry>

#include "elements.hpp"

namespace stagger::scene_model {

namespace {

// A joint between point a (body a) and point b (body b), its rows in this order:
//   coincident (3, m):  Phi = p_a - p_b,  B = J_a - J_b,  g = bias_a - bias_b
//   a dot row (1):      Phi = u . w,  u = R_a s,  w = R_b c
//     B = (s x R_a^T w)^T on w_a, (c x R_b^T u)^T on w_b
//     g = (R_a (w_a x (w_a x s))) . w + 2 ud . wd + u . (R_b (w_b x (w_b x c))),  ud = R_a (w_a x s), wd = R_b (w_b x c)
//   an offset row (1):  Phi = u . d - f(t),  u = R_a s,  d = p_b - p_a  (f only on the last offset row, a driver)
//     B = u^T (J_b - J_a) + (s x R_a^T d)^T on w_a,  dPhi/dt = -f'(t)
//     g = (R_a (w_a x (w_a x s))) . d + 2 ud . dd + u . (bias_b - bias_a) - f''(t)
class Joint final : public ConstraintElement {
 public:
  struct Dot {
    Eigen::Vector3d s, c;
  };
  Joint(const Layout& layout, PointSpec3 a, PointSpec3 b, bool coincident, std::vector<Dot> dots,
        std::vector<Eigen::Vector3d> offsets = {}, std::optional<Expression> drive = std::nullopt)
      : layout_(layout), a_(std::move(a)), b_(std::move(b)), coincident_(coincident), dots_(std::move(dots)),
        offsets_(std::move(offsets)), drive_(std::move(drive)) {}
  int rows() const override {
    return (coincident_ ? 3 : 0) + static_cast<int>(dots_.size()) + static_cast<int>(offsets_.size());
  }
  bool rheonomic() const override { return (drive_ && drive_->depends_on_t()) || a_.moving() || b_.moving(); }
  void phi(const Eigen::VectorXd& q, const Eigen::VectorXd&, double t, Eigen::Ref<Eigen::VectorXd> out) const override {
    int r = 0;
    const Eigen::Matrix3d Ra = layout_.rotation(a_.body, q), Rb = layout_.rotation(b_.body, q);
    const Eigen::Vector3d gap = layout_.position3(b_, q, Rb, t) - layout_.position3(a_, q, Ra, t);
    if (coincident_) {
      out.segment<3>(0) = -gap;
      r = 3;
    }
    for (const Dot& d : dots_) out[r++] = (Ra * d.s).dot(Rb * d.c);
    for (const Eigen::Vector3d& s : offsets_) out[r++] = (Ra * s).dot(gap);
    if (drive_) out[r - 1] -= drive_->eval(t).value;
  }
  void jacobian(const Eigen::VectorXd& q, double t, JacobianSink& out) const override {
    int r = 0;
    const Eigen::Matrix3d Ra = layout_.rotation(a_.body, q), Rb = layout_.rotation(b_.body, q);
    if (coincident_) {
      // Row r of J_a - J_b: e_r on the translations, l x (R^T e_r) = l x (row r of R) on the rotations.
      for (const auto& [p, R, sign] : {std::tuple{&a_, &Ra, 1.0}, std::tuple{&b_, &Rb, -1.0}}) {
        if (p->body < 0) continue;
        const int i = layout_.bodies[static_cast<std::size_t>(p->body)].voffset;
        for (int row = 0; row < 3; ++row) {
          out.add(row, i + row, sign);
          const Eigen::Vector3d turn = p->local.cross(R->row(row).transpose()) * sign;
          for (int k = 0; k < 3; ++k) out.add(row, i + 3 + k, turn[k]);
        }
      }
      r = 3;
    }
    for (const Dot& d : dots_) {
      const Eigen::Vector3d u = Ra * d.s, w = Rb * d.c;
      add_turn(a_.body, d.s.cross(Ra.transpose() * w), out, r);
      add_turn(b_.body, d.c.cross(Rb.transpose() * u), out, r);
      ++r;
    }
    const Eigen::Vector3d gap = layout_.position3(b_, q, Rb, t) - layout_.position3(a_, q, Ra, t);
    for (const Eigen::Vector3d& s : offsets_) {
      const Eigen::Vector3d u = Ra * s;
      layout_.add_jacobian3(b_, q, u, out, r);
      layout_.add_jacobian3(a_, q, -u, out, r);
      add_turn(a_.body, s.cross(Ra.transpose() * gap), out, r);
      ++r;
    }
  }
  // dPhi/dt at fixed q: the moving ground point's p_t in the coincident and offset rows, the driver's -f'.
  void phi_t(const Eigen::VectorXd& q, double t, Eigen::Ref<Eigen::VectorXd> out) const override {
    out.setZero();
    int r = 0;
    const Eigen::Vector3d gap_t = layout_.rate3(b_, t) - layout_.rate3(a_, t);
    if (coincident_) {
      out.segment<3>(0) = -gap_t;
      r = 3;
    }
    r += static_cast<int>(dots_.size());
    if (!offsets_.empty() && (a_.moving() || b_.moving())) {
      const Eigen::Matrix3d Ra = layout_.rotation(a_.body, q);
      for (const Eigen::Vector3d& s : offsets_) out[r++] = (Ra * s).dot(gap_t);
    }
    if (drive_) out[rows() - 1] -= drive_->eval(t).d1;
  }
  void g(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t, Eigen::Ref<Eigen::VectorXd> out) const override {
    int r = 0;
    const Eigen::Matrix3d Ra = layout_.rotation(a_.body, q), Rb = layout_.rotation(b_.body, q);
    if (coincident_) {
      out.segment<3>(0) = layout_.bias3(a_, v, Ra, t) - layout_.bias3(b_, v, Rb, t);
      r = 3;
    }
    const Eigen::Vector3d wa = body_rate(a_.body, v), wb = body_rate(b_.body, v);
    for (const Dot& d : dots_) {
      const Eigen::Vector3d u = Ra * d.s, w = Rb * d.c;
      const Eigen::Vector3d ud = Ra * wa.cross(d.s), wd = Rb * wb.cross(d.c);
      out[r++] = (Ra * wa.cross(wa.cross(d.s))).dot(w) + 2.0 * ud.dot(wd) + u.dot(Rb * wb.cross(wb.cross(d.c)));
    }
    if (offsets_.empty()) return;
    const Eigen::Vector3d gap = layout_.position3(b_, q, Rb, t) - layout_.position3(a_, q, Ra, t);
    const Eigen::Vector3d gap_d = layout_.velocity3(b_, v, Rb, t) - layout_.velocity3(a_, v, Ra, t);
    const Eigen::Vector3d bias = layout_.bias3(b_, v, Rb, t) - layout_.bias3(a_, v, Ra, t);
    for (const Eigen::Vector3d& s : offsets_) {
      const Eigen::Vector3d u = Ra * s, ud = Ra * wa.cross(s);
      out[r++] = (Ra * wa.cross(wa.cross(s))).dot(gap) + 2.0 * ud.dot(gap_d) + u.dot(bias);
    }
    if (drive_) out[r - 1] -= drive_->eval(t).d2;
  }

 private:
  void add_turn(int body, const Eigen::Vector3d& row, JacobianSink& out, int r) const {
    if (body < 0) return;
    const int i = layout_.bodies[static_cast<std::size_t>(body)].voffset + 3;
    for (int k = 0; k < 3; ++k) out.add(r, i + k, row[k]);
  }
  Eigen::Vector3d body_rate(int body, const Eigen::VectorXd& v) const {
    if (body < 0) return Eigen::Vector3d::Zero();
    return v.segment<3>(layout_.bodies[static_cast<std::size_t>(body)].voffset + 3);
  }
  const Layout& layout_;
  PointSpec3 a_, b_;
  bool coincident_;
  std::vector<Dot> dots_;
  std::vector<Eigen::Vector3d> offsets_;
  std::optional<Expression> drive_;
};

// Distance: Phi = scale (|d|^2 - L^2), d = p_a - p_b; B = 2 scale d^T (J_a - J_b); dPhi/dt = 2 scale d . d_t
// (a moving ground point's p_t); g = 2 scale (|dd|^2 + d . (bias_a - bias_b)) with dd the whole rate of d.
class Distance3 final : public ConstraintElement {
 public:
  Distance3(const Layout& layout, PointSpec3 a, PointSpec3 b, double length, double scale)
      : layout_(layout), a_(std::move(a)), b_(std::move(b)), length_(length), scale_(scale) {}
  int rows() const override { return 1; }
  bool rheonomic() const override { return a_.moving() || b_.moving(); }
  void phi(const Eigen::VectorXd& q, const Eigen::VectorXd&, double t, Eigen::Ref<Eigen::VectorXd> out) const override {
    out[0] = scale_ * (gap(q, t).squaredNorm() - length_ * length_);
  }
  void jacobian(const Eigen::VectorXd& q, double t, JacobianSink& out) const override {
    const Eigen::Vector3d d = gap(q, t);
    layout_.add_jacobian3(a_, q, 2.0 * scale_ * d, out, 0);
    layout_.add_jacobian3(b_, q, -2.0 * scale_ * d, out, 0);
  }
  void phi_t(const Eigen::VectorXd& q, double t, Eigen::Ref<Eigen::VectorXd> out) const override {
    out[0] = 2.0 * scale_ * gap(q, t).dot(layout_.rate3(a_, t) - layout_.rate3(b_, t));
  }
  void g(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t, Eigen::Ref<Eigen::VectorXd> out) const override {
    const Eigen::Vector3d dd = layout_.velocity3(a_, q, v, t) - layout_.velocity3(b_, q, v, t);
    const Eigen::Vector3d bias = layout_.bias3(a_, q, v, t) - layout_.bias3(b_, q, v, t);
    out[0] = 2.0 * scale_ * (dd.squaredNorm() + gap(q, t).dot(bias));
  }

 private:
  Eigen::Vector3d gap(const Eigen::VectorXd& q, double t) const {
    return layout_.position3(a_, q, t) - layout_.position3(b_, q, t);
  }
  const Layout& layout_;
  PointSpec3 a_, b_;
  double length_, scale_;
};

// The angle of body b relative to body a about an axis fixed in a: from n_a = R_a na to n_b = R_b nb about
// u = R_a s (s, na, nb unit, na perpendicular to s; world vectors below),
//   theta = atan2(Y, X),  Y = u . (n_a x n_b),  X = n_a . n_b
//   dtheta/dt = (w_b - w_a) . k,  k = (X P + Y C) / D,  P = n_b x (u x n_a),  C = n_a x n_b,  D = X^2 + Y^2
// (w world angular velocities; when n_b is perpendicular to u, k = u), and along the motion
//   d2theta/dt2 = (wd_b - wd_a) . k + (w_b - w_a) . kd:  the first term is B a, the second is g.
struct RelativeAngle3 {
  const Layout* layout = nullptr;
  int a = -1, b = -1;
  Eigen::Vector3d s, na, nb;

  struct Value {
    double theta = 0.0, rate = 0.0, rate_d = 0.0;  // theta, dtheta/dt, the g term (w_b - w_a) . kd
    Eigen::Vector3d k;                              // world
  };
  Value eval(const Eigen::VectorXd& q, const Eigen::VectorXd* v) const {
    const Eigen::Matrix3d Ra = layout->rotation(a, q), Rb = layout->rotation(b, q);
    const Eigen::Vector3d u = Ra * s, ea = Ra * na, eb = Rb * nb;
    const double X = ea.dot(eb), Y = u.dot(ea.cross(eb)), D = X * X + Y * Y;
    const Eigen::Vector3d m = u.cross(ea), P = eb.cross(m), C = ea.cross(eb);
    Value out;
    out.theta = std::atan2(Y, X);
    out.k = (X * P + Y * C) / D;
    if (v == nullptr) return out;
    const Eigen::Vector3d wa = layout->angular_velocity(a, q, *v), wb = layout->angular_velocity(b, q, *v);
    const Eigen::Vector3d rel = wb - wa;
    out.rate = rel.dot(out.k);
    // Time derivatives of every vector: u, e_a turn with w_a, e_b with w_b.
    const Eigen::Vector3d ud = wa.cross(u), ead = wa.cross(ea), ebd = wb.cross(eb);
    const double Xd = ead.dot(eb) + ea.dot(ebd);
    const double Yd = rel.dot(P);
    const Eigen::Vector3d md = ud.cross(ea) + u.cross(ead);
    const Eigen::Vector3d Pd = ebd.cross(m) + eb.cross(md), Cd = ead.cross(eb) + ea.cross(ebd);
    const double Dd = 2.0 * (X * Xd + Y * Yd);
    const Eigen::Vector3d kd = (Xd * P + X * Pd + Yd * C + Y * Cd) / D - out.k * (Dd / D);
    out.rate_d = rel.dot(kd);
    return out;
  }
  // Row `row` of B += weight * dtheta/dv: k on w_b, -k on w_a (each turned to its principal frame).
  void add_jacobian(const Eigen::VectorXd& q, const Eigen::Vector3d& k, double weight, JacobianSink& out, int row) const {
    for (const auto& [body, sign] : {std::pair{b, 1.0}, std::pair{a, -1.0}}) {
      if (body < 0) continue;
      const Eigen::Vector3d turn = layout->rotation(body, q).transpose() * k * (sign * weight);
      const int i = layout->bodies[static_cast<std::size_t>(body)].voffset + 3;
      for (int j = 0; j < 3; ++j) out.add(row, i + j, turn[j]);
    }
  }
};

double wrap(double angle) { return std::remainder(angle, 2.0 * std::acos(-1.0)); }

// Driven rotation: Phi = wrap(theta - f(t)) (rad), B = dtheta/dv, dPhi/dt = -f', g = (w_b - w_a) . kd - f''.
class DrivenRotation final : public ConstraintElement {
 public:
  DrivenRotation(RelativeAngle3 angle, Expression f) : angle_(std::move(angle)), f_(std::move(f)) {}
  int rows() const override { return 1; }
  bool rheonomic() const override { return f_.depends_on_t(); }
  void phi(const Eigen::VectorXd& q, const Eigen::VectorXd&, double t, Eigen::Ref<Eigen::VectorXd> out) const override {
    out[0] = wrap(angle_.eval(q, nullptr).theta - f_.eval(t).value);
  }
  void jacobian(const Eigen::VectorXd& q, double, JacobianSink& out) const override {
    angle_.add_jacobian(q, angle_.eval(q, nullptr).k, 1.0, out, 0);
  }
  void phi_t(const Eigen::VectorXd&, double t, Eigen::Ref<Eigen::VectorXd> out) const override { out[0] = -f_.eval(t).d1; }
  void g(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t, Eigen::Ref<Eigen::VectorXd> out) const override {
    out[0] = angle_.eval(q, &v).rate_d - f_.eval(t).d2;
  }

 private:
  RelativeAngle3 angle_;
  Expression f_;
};

// Uniform gravity on every rigid body's centre of mass; potential -m g . x.
class Gravity3 final : public ForceElement {
 public:
  Gravity3(const Layout& layout, Eigen::Vector3d g) : layout_(layout), g_(std::move(g)) {}
  void add(const Eigen::VectorXd&, const Eigen::VectorXd&, double, Eigen::Ref<Eigen::VectorXd> Q) const override {
    for (const BodyInfo& b : layout_.bodies) Q.segment<3>(b.voffset) += b.mass * g_;
  }
  double potential(const Eigen::VectorXd& q, double) const override {
    double u = 0.0;
    for (const BodyInfo& b : layout_.bodies) u -= b.mass * g_.dot(q.segment<3>(b.offset));
    return u;
  }

 private:
  const Layout& layout_;
  Eigen::Vector3d g_;
};

// Constant world-frame force at a point; potential -F . p.
class PointForce3 final : public ForceElement {
 public:
  PointForce3(const Layout& layout, PointSpec3 p, Eigen::Vector3d f) : layout_(layout), p_(std::move(p)), f_(std::move(f)) {}
  void add(const Eigen::VectorXd& q, const Eigen::VectorXd&, double, Eigen::Ref<Eigen::VectorXd> Q) const override {
    layout_.add_force3(p_, q, f_, Q);
  }
  double potential(const Eigen::VectorXd& q, double t) const override { return -f_.dot(layout_.position3(p_, q, t)); }

 private:
  const Layout& layout_;
  PointSpec3 p_;
  Eigen::Vector3d f_;
};

// A constant moment on a body: world frame (Q_w += R^T tau) or the body's (Q_w += V^T tau_b). It does work
// that no potential of the configuration accounts for: not conservative (no energy figure).
class Moment3 final : public ForceElement {
 public:
  Moment3(const Layout& layout, int body, Eigen::Vector3d tau, bool body_frame)
      : layout_(layout), body_(body), tau_(std::move(tau)), body_frame_(body_frame) {}
  void add(const Eigen::VectorXd& q, const Eigen::VectorXd&, double, Eigen::Ref<Eigen::VectorXd> Q) const override {
    const BodyInfo& b = layout_.bodies[static_cast<std::size_t>(body_)];
    Q.segment<3>(b.voffset + 3) += body_frame_ ? Eigen::Vector3d(b.principal.transpose() * tau_)
                                                : Eigen::Vector3d(layout_.rotation(body_, q).transpose() * tau_);
  }
  double potential(const Eigen::VectorXd&, double) const override { return 0.0; }
  bool conservative() const override { return false; }

 private:
  const Layout& layout_;
  int body_;
  Eigen::Vector3d tau_;
  bool body_frame_;
};

// Linear spring-damper between two points: tension k (|d| - L0) + c (u . dd), -tension u at a, +tension u at b.
class Spring3 final : public ForceElement {
 public:
  Spring3(const Layout& layout, PointSpec3 a, PointSpec3 b, double k, double c, double rest)
      : layout_(layout), a_(std::move(a)), b_(std::move(b)), k_(k), c_(c), rest_(rest) {}
  void add(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t, Eigen::Ref<Eigen::VectorXd> Q) const override {
    const Eigen::Vector3d d = layout_.position3(a_, q, t) - layout_.position3(b_, q, t);
    const double len = d.norm();
    if (!(len > 0.0)) return;  // coincident points: no direction, no force
    const Eigen::Vector3d u = d / len;
    const Eigen::Vector3d dd = layout_.velocity3(a_, q, v, t) - layout_.velocity3(b_, q, v, t);
    const double tension = k_ * (len - rest_) + c_ * u.dot(dd);
    layout_.add_force3(a_, q, -tension * u, Q);
    layout_.add_force3(b_, q, tension * u, Q);
  }
  double potential(const Eigen::VectorXd& q, double t) const override {
    const double stretch = (layout_.position3(a_, q, t) - layout_.position3(b_, q, t)).norm() - rest_;
    return 0.5 * k_ * stretch * stretch;
  }
  // A moving end does work on the system: no energy figure then.
  bool conservative() const override { return c_ == 0.0 && !a_.moving() && !b_.moving(); }

 private:
  const Layout& layout_;
  PointSpec3 a_, b_;
  double k_, c_, rest_;
};

// Rotational spring-damper about an axis: r = wrap(theta - r0), tau = -k r - c dtheta/dt,
// Q += tau dtheta/dv^T; potential k r^2 / 2.
class RotationalSpring3 final : public ForceElement {
 public:
  RotationalSpring3(RelativeAngle3 angle, double k, double c, double rest) : angle_(std::move(angle)), k_(k), c_(c), rest_(rest) {}
  void add(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double, Eigen::Ref<Eigen::VectorXd> Q) const override {
    const RelativeAngle3::Value a = angle_.eval(q, &v);
    const double tau = -k_ * wrap(a.theta - rest_) - c_ * a.rate;
    for (const auto& [body, sign] : {std::pair{angle_.b, 1.0}, std::pair{angle_.a, -1.0}}) {
      if (body < 0) continue;
      const BodyInfo& info = angle_.layout->bodies[static_cast<std::size_t>(body)];
      Q.segment<3>(info.voffset + 3) += angle_.layout->rotation(body, q).transpose() * a.k * (sign * tau);
    }
  }
  double potential(const Eigen::VectorXd& q, double) const override {
    const double r = wrap(angle_.eval(q, nullptr).theta - rest_);
    return 0.5 * k_ * r * r;
  }
  bool conservative() const override { return c_ == 0.0; }

 private:
  RelativeAngle3 angle_;
  double k_, c_, rest_;
};

Eigen::Vector3d finite3(const desc::Vec2& v, const FieldPath& path) {
  const Eigen::Vector3d out(v.x, v.y, v.z);
  if (!out.allFinite()) throw SceneError(path, "must be finite");
  return out;
}

// A body-fixed direction, unit length, in the principal frame of its body (world for the ground, body -1).
Eigen::Vector3d axis_in(const Layout& layout, int body, const desc::Vec2& axis, const FieldPath& path) {
  const Eigen::Vector3d a = finite3(axis, path);
  if (!(a.norm() > 0.0)) throw SceneError(path, "the axis must be a non-zero vector");
  const Eigen::Vector3d unit = a.normalized();
  if (body < 0) return unit;
  return layout.bodies[static_cast<std::size_t>(body)].principal.transpose() * unit;
}

// A normal: its part perpendicular to the axis (both in the body's frame as given), unit, in the principal frame.
Eigen::Vector3d normal_in(const Layout& layout, int body, const desc::Vec2& axis, const desc::Vec2& normal,
                          const FieldPath& path) {
  const Eigen::Vector3d a(axis.x, axis.y, axis.z);  // checked by axis_in
  const Eigen::Vector3d given = finite3(normal, path);
  Eigen::Vector3d n = given;
  if (a.norm() > 0.0) n -= n.dot(a) / a.squaredNorm() * a;
  if (!(n.norm() > 1e-12 * std::max(1.0, given.norm()))) throw SceneError(path, "the normal must not be zero or parallel to the axis");
  const Eigen::Vector3d unit = n.normalized();
  if (body < 0) return unit;
  return layout.bodies[static_cast<std::size_t>(body)].principal.transpose() * unit;
}

// Two unit vectors perpendicular to the unit vector n, and to each other.
std::pair<Eigen::Vector3d, Eigen::Vector3d> perpendiculars(const Eigen::Vector3d& n) {
  const Eigen::Vector3d seed = std::abs(n.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  const Eigen::Vector3d u1 = n.cross(seed).normalized();
  return {u1, n.cross(u1)};
}

int body_of(const Layout& layout, const std::string& name, const FieldPath& path) {
  if (name.empty() || name == "ground") return -1;
  const int b = layout.find_body(name);
  if (b < 0) throw SceneError(path, "unknown body '" + name + "'");
  return b;
}

void require_body(const PointSpec3& a, const PointSpec3& b, const FieldPath& path) {
  if (a.body < 0 && b.body < 0) throw SceneError(path, "both points are on the ground: the row would be constant");
  if (a.body == b.body) throw SceneError(path.child("b"), "both points are on the same body: the rows would be constant");
}

std::string spatial_kinds() {
  return "spherical, revolute (with axis_a and axis_b), universal, prismatic, cylindrical, fixed, distance, "
         "point_on_line, point_on_plane, driven_rotation, driven_translation";
}

// The joints with a frame on each side (proto/scene.proto): the axes kept parallel (u_1 . w, u_2 . w), and
// with a normal the twist row (R_a normal_a) . (R_b (axis_b x normal_b)); translation rows u_1 . d, u_2 . d.
template <class Kind>
std::shared_ptr<const ConstraintElement> frame_joint(const Layout& layout, const Kind& s, const FieldPath& p, bool coincident,
                                                     bool twist, bool slide) {
  PointSpec3 a = layout.point3(s.a, p.child("a")), b = layout.point3(s.b, p.child("b"));
  require_body(a, b, p);
  const Eigen::Vector3d na = axis_in(layout, a.body, s.axis_a, p.child("axis_a"));
  const Eigen::Vector3d nb = axis_in(layout, b.body, s.axis_b, p.child("axis_b"));
  const auto [u1, u2] = perpendiculars(na);
  std::vector<Joint::Dot> dots{{u1, nb}, {u2, nb}};
  if (twist) {
    if constexpr (requires { s.normal_a; }) {
      const Eigen::Vector3d ra = normal_in(layout, a.body, s.axis_a, s.normal_a, p.child("normal_a"));
      const Eigen::Vector3d rb = normal_in(layout, b.body, s.axis_b, s.normal_b, p.child("normal_b"));
      dots.push_back({ra, nb.cross(rb)});
    }
  }
  std::vector<Eigen::Vector3d> offsets;
  if (slide) offsets = {u1, u2};
  return std::make_shared<Joint>(layout, std::move(a), std::move(b), coincident, std::move(dots), std::move(offsets));
}

RelativeAngle3 relative_angle(const Layout& layout, const std::string& body_a, const std::string& body_b,
                              const desc::Vec2& axis, const desc::Vec2& normal_a, const desc::Vec2& normal_b,
                              const FieldPath& p) {
  RelativeAngle3 angle;
  angle.layout = &layout;
  angle.a = body_of(layout, body_a, p.child("body_a"));
  angle.b = body_of(layout, body_b, p.child("body_b"));
  if (angle.a == angle.b) throw SceneError(p.child("body_b"), "body_a and body_b are the same");
  angle.s = axis_in(layout, angle.a, axis, p.child("axis_a"));
  angle.na = normal_in(layout, angle.a, axis, normal_a, p.child("normal_a"));
  const Eigen::Vector3d nb = finite3(normal_b, p.child("normal_b"));
  if (!(nb.norm() > 0.0)) throw SceneError(p.child("normal_b"), "must not be zero");
  angle.nb = angle.b < 0 ? Eigen::Vector3d(nb.normalized())
                         : Eigen::Vector3d(layout.bodies[static_cast<std::size_t>(angle.b)].principal.transpose() * nb.normalized());
  return angle;
}

std::shared_ptr<const ConstraintElement> point_on_line3(const Layout& layout, const desc::PointOnLine& s, const FieldPath& p) {
  // The line: through line_point of line_body (from its centre of mass; the world for the ground), along
  // direction: Phi = u_k . (p - c), u_1, u_2 perpendicular to the direction (2 rows, m).
  const int body = body_of(layout, s.line_body, p.child("line_body"));
  PointSpec3 c{body, finite3(s.line_point, p.child("line_point")), nullptr};
  if (body >= 0) c.local = layout.bodies[static_cast<std::size_t>(body)].principal.transpose() * c.local;
  PointSpec3 pt = layout.point3(s.point, p.child("point"));
  if (pt.body == c.body) throw SceneError(p.child("point"), "the point is on the line's own body: the rows would be constant");
  const auto [u1, u2] = perpendiculars(axis_in(layout, body, s.direction, p.child("direction")));
  return std::make_shared<Joint>(layout, std::move(c), std::move(pt), false, std::vector<Joint::Dot>{},
                                 std::vector<Eigen::Vector3d>{u1, u2});
}

std::shared_ptr<const ConstraintElement> simple_joint(const Layout& layout, const desc::Constraint& c, const FieldPath& path) {
  if (const auto* s = std::get_if<desc::Spherical>(&c.kind)) {
    const FieldPath p = path.child("spherical");
    PointSpec3 a = layout.point3(s->a, p.child("a")), b = layout.point3(s->b, p.child("b"));
    require_body(a, b, p);
    return std::make_shared<Joint>(layout, std::move(a), std::move(b), true, std::vector<Joint::Dot>{});
  }
  if (const auto* s = std::get_if<desc::Revolute>(&c.kind)) {
    const FieldPath p = path.child("revolute");
    if (!s->axis_a) throw SceneError(p.child("axis_a"), "a spatial revolute joint needs its axis in body a (axis_a)");
    if (!s->axis_b) throw SceneError(p.child("axis_b"), "a spatial revolute joint needs its axis in body b (axis_b)");
    desc::Cylindrical as_frame{s->a, s->b, *s->axis_a, *s->axis_b};
    return frame_joint(layout, as_frame, p, true, false, false);
  }
  if (const auto* s = std::get_if<desc::Universal>(&c.kind)) {
    const FieldPath p = path.child("universal");
    PointSpec3 a = layout.point3(s->a, p.child("a")), b = layout.point3(s->b, p.child("b"));
    require_body(a, b, p);
    const Eigen::Vector3d na = axis_in(layout, a.body, s->axis_a, p.child("axis_a"));
    const Eigen::Vector3d nb = axis_in(layout, b.body, s->axis_b, p.child("axis_b"));
    return std::make_shared<Joint>(layout, std::move(a), std::move(b), true, std::vector<Joint::Dot>{{na, nb}});
  }
  if (const auto* s = std::get_if<desc::Prismatic>(&c.kind)) return frame_joint(layout, *s, path.child("prismatic"), false, true, true);
  if (const auto* s = std::get_if<desc::Cylindrical>(&c.kind)) return frame_joint(layout, *s, path.child("cylindrical"), false, false, true);
  if (const auto* s = std::get_if<desc::Fixed>(&c.kind)) return frame_joint(layout, *s, path.child("fixed"), true, true, false);
  return nullptr;
}

std::shared_ptr<const ConstraintElement> other_constraint(const Layout& layout, const desc::Constraint& c, const FieldPath& path) {
  if (const auto* s = std::get_if<desc::Distance>(&c.kind)) {
    const FieldPath p = path.child("distance");
    PointSpec3 a = layout.point3(s->a, p.child("a")), b = layout.point3(s->b, p.child("b"));
    require_body(a, b, p);
    if (!(s->length > 0.0) || !std::isfinite(s->length)) {
      throw SceneError(p.child("length"), "length must be > 0 (m), got " + std::to_string(s->length));
    }
    const double scale = s->form == desc::Distance::Form::scaled ? 1.0 / (2.0 * s->length) : 1.0;
    return std::make_shared<Distance3>(layout, std::move(a), std::move(b), s->length, scale);
  }
  if (const auto* s = std::get_if<desc::PointOnLine>(&c.kind)) return point_on_line3(layout, *s, path.child("point_on_line"));
  if (const auto* s = std::get_if<desc::PointOnPlane>(&c.kind)) {
    const FieldPath p = path.child("point_on_plane");
    PointSpec3 a = layout.point3(s->a, p.child("a")), b = layout.point3(s->b, p.child("b"));
    require_body(a, b, p);
    const Eigen::Vector3d n = axis_in(layout, a.body, s->normal, p.child("normal"));
    return std::make_shared<Joint>(layout, std::move(a), std::move(b), false, std::vector<Joint::Dot>{},
                                   std::vector<Eigen::Vector3d>{n});
  }
  if (const auto* s = std::get_if<desc::DrivenTranslation>(&c.kind)) {
    const FieldPath p = path.child("driven_translation");
    PointSpec3 a = layout.point3(s->a, p.child("a")), b = layout.point3(s->b, p.child("b"));
    require_body(a, b, p);
    const Eigen::Vector3d n = axis_in(layout, a.body, s->axis_a, p.child("axis_a"));
    return std::make_shared<Joint>(layout, std::move(a), std::move(b), false, std::vector<Joint::Dot>{},
                                   std::vector<Eigen::Vector3d>{n}, parse_expression(s->expression, p.child("expression")));
  }
  if (const auto* s = std::get_if<desc::DrivenRotation>(&c.kind)) {
    const FieldPath p = path.child("driven_rotation");
    return std::make_shared<DrivenRotation>(relative_angle(layout, s->body_a, s->body_b, s->axis_a, s->normal_a, s->normal_b, p),
                                            parse_expression(s->expression, p.child("expression")));
  }
  return nullptr;
}

}  // namespace

std::shared_ptr<const ConstraintElement> make_spatial_constraint(const Layout& layout, const desc::Constraint& c,
                                                                 const FieldPath& path) {
  if (auto joint = simple_joint(layout, c, path)) return joint;
  if (auto other = other_constraint(layout, c, path)) return other;
  if (std::holds_alternative<std::monostate>(c.kind)) {
    throw SceneError(path, "constraint '" + c.name + "' has no kind (in a spatial scene: " + spatial_kinds() + ")");
  }
  throw SceneError(path, "constraint '" + c.name + "' is of a planar kind; a spatial scene has " + spatial_kinds() +
                             " (docs/limits.md)");
}

std::shared_ptr<const ForceElement> make_spatial_force(const Layout& layout, const desc::Force& f, const FieldPath& path) {
  if (const auto* s = std::get_if<desc::Gravity>(&f.kind)) {
    return std::make_shared<Gravity3>(layout, finite3(s->g, path.child("gravity").child("g")));
  }
  if (const auto* s = std::get_if<desc::PointForce>(&f.kind)) {
    const FieldPath p = path.child("point_force");
    PointSpec3 pt = layout.point3(s->point, p.child("point"));
    if (pt.body < 0) throw SceneError(p.child("point"), "a point force must act on a body");
    return std::make_shared<PointForce3>(layout, std::move(pt), finite3(s->force, p.child("force")));
  }
  auto nonnegative = [](double value, const FieldPath& p, const char* unit) {
    if (!(value >= 0.0) || !std::isfinite(value)) {
      throw SceneError(p, std::string("must be a finite value >= 0 (") + unit + "), got " + std::to_string(value));
    }
  };
  if (const auto* s = std::get_if<desc::Spring>(&f.kind)) {
    const FieldPath p = path.child("spring");
    PointSpec3 a = layout.point3(s->a, p.child("a")), b = layout.point3(s->b, p.child("b"));
    nonnegative(s->stiffness, p.child("stiffness"), "N/m");
    nonnegative(s->damping, p.child("damping"), "N s/m");
    nonnegative(s->rest_length, p.child("rest_length"), "m");
    return std::make_shared<Spring3>(layout, std::move(a), std::move(b), s->stiffness, s->damping, s->rest_length);
  }
  if (const auto* s = std::get_if<desc::Torque>(&f.kind)) {
    const FieldPath p = path.child("torque");
    const int body = body_of(layout, s->body, p.child("body"));
    if (body < 0) throw SceneError(p.child("body"), "a torque must act on a body, not the ground");
    if (s->torque != 0.0) throw SceneError(p.child("torque"), "a spatial torque is a vector: give 'moment'");
    return std::make_shared<Moment3>(layout, body, finite3(s->moment, p.child("moment")), s->body_frame);
  }
  if (const auto* s = std::get_if<desc::RotationalSpring>(&f.kind)) {
    const FieldPath p = path.child("rotational_spring");
    nonnegative(s->stiffness, p.child("stiffness"), "N m/rad");
    nonnegative(s->damping, p.child("damping"), "N m s/rad");
    if (!std::isfinite(s->rest_angle)) throw SceneError(p.child("rest_angle"), "must be finite");
    return std::make_shared<RotationalSpring3>(relative_angle(layout, s->body_a, s->body_b, s->axis_a, s->normal_a, s->normal_b, p),
                                               s->stiffness, s->damping, s->rest_angle);
  }
  if (std::holds_alternative<std::monostate>(f.kind)) {
    throw SceneError(path, "force '" + f.name + "' has no kind (in a spatial scene: gravity, point_force, torque, spring, "
                           "rotational_spring)");
  }
  throw SceneError(path, "force '" + f.name + "' is of a planar kind; a spatial scene has gravity, point_force, torque "
                         "(moment), spring and rotational_spring (docs/limits.md)");
}

}  // namespace stagger::scene_model
