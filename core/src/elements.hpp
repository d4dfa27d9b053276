// Internal: body layout, point kinematics and the element interfaces of the model.
#pragma once

#include <map>
#include <unordered_map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "stagger_core/description.hpp"
#include "stagger_core/expression.hpp"

namespace stagger::scene_model {

/// Where a constraint element writes its entries of B: a dense block or sparse triplets.
/// Rows are the element's own (0 .. rows()-1); the sink adds the element's first row.
class JacobianSink {
 public:
  virtual ~JacobianSink() = default;
  virtual void add(int row, int col, double value) = 0;
  int row0 = 0;
};

enum class BodyKind { particle, rotor, planar, rigid };

struct BodyInfo {
  std::string name;
  BodyKind kind;
  int offset = 0;  // index of the body's first coordinate in q
  int ndof = 0;    // velocities: particle 2 (x, y), rotor 1 (angle), planar 3 (x, y, angle), rigid 6
  int ix = -1, iy = -1, ith = -1;  // indices of x, y and the angle in q and v (-1: none); not for rigid bodies
  // A rigid (spatial) body: q holds (x, y, z, e0, e1, e2, e3) at offset (position of the centre of mass,
  // world frame; the unit quaternion of the body frame, scalar first), v holds (vx, vy, vz, w1, w2, w3) at
  // voffset (velocity of the centre of mass, world frame; angular velocity about the principal axes).
  int nq = 0;                 // coordinates: ndof but 7 for a rigid body
  int voffset = 0;            // index of the body's first velocity in v (= offset in a planar scene)
  Eigen::Matrix3d principal = Eigen::Matrix3d::Identity();  // V: body frame <- principal frame, det +1
  Eigen::Vector3d principal_inertia = Eigen::Vector3d::Zero();  // about the centre of mass (kg m^2)
  std::map<std::string, Eigen::Vector3d> points3;  // rigid body: principal frame, from the centre of mass
  double mass = 0.0;
  double inertia = 0.0;
  Eigen::Vector2d pivot = Eigen::Vector2d::Zero();  // rotor
  Eigen::Vector2d com = Eigen::Vector2d::Zero();    // rotor, body frame
  std::map<std::string, Eigen::Vector2d> points;     // body frame
};

/// A ground point on a prescribed path (PointRef.at_t): x(t), y(t) (and z(t), spatial scenes) with their exact
/// time derivatives.
struct PointPath {
  Expression x, y, z;
  /// Column k of the result: d^k p/dt^k at t (k = 0, 1, 2), m, m/s, m/s^2 (the plane's x, y).
  Eigen::Matrix<double, 2, 3> eval(double t) const {
    const Taylor2 ex = x.eval(t), ey = y.eval(t);
    Eigen::Matrix<double, 2, 3> out;
    out << ex.value, ex.d1, ex.d2, ey.value, ey.d1, ey.d2;
    return out;
  }
  /// The same in space: rows x, y, z.
  Eigen::Matrix3d eval3(double t) const {
    const Taylor2 ex = x.eval(t), ey = y.eval(t), ez = z.eval(t);
    Eigen::Matrix3d out;
    out << ex.value, ex.d1, ex.d2, ey.value, ey.d1, ey.d2, ez.value, ez.d1, ez.d2;
    return out;
  }
  bool depends_on_t() const { return x.depends_on_t() || y.depends_on_t() || z.depends_on_t(); }
};

/// A point resolved against the layout: body -1 is the ground, `local` then a world point, or with
/// `path` a moving world point (local unused).
struct PointSpec {
  int body = -1;
  Eigen::Vector2d local = Eigen::Vector2d::Zero();
  std::shared_ptr<const PointPath> path;  // ground points only; null: fixed
  bool moving() const { return path != nullptr; }
};

/// A point of a spatial scene: body -1 is the ground (`local` then a world point, or with `path` a moving
/// world point, local unused); on a rigid body, `local` is in the body's principal frame, from its centre of mass.
struct PointSpec3 {
  int body = -1;
  Eigen::Vector3d local = Eigen::Vector3d::Zero();
  std::shared_ptr<const PointPath> path;  // ground points only; null: fixed
  bool moving() const { return path != nullptr; }
};

struct Layout {
  std::vector<BodyInfo> bodies;
  std::unordered_map<std::string, int> body_index;  // name -> index in bodies
  int n = 0;        // velocities (the size of v, a, f = B^T lambda, M)
  int nq = 0;       // coordinates (the size of q): n but for the quaternions of rigid bodies
  bool spatial = false;  // the scene's bodies are rigid (spatial) bodies

  // ---- spatial scenes (spatial.cpp): the point kinematics of rigid bodies, in 3-D ----
  /// Resolves a PointRef of a spatial scene (a ground point `at`, with z); throws SceneError at `path`.
  PointSpec3 point3(const desc::PointRef& ref, const FieldPath& path) const;
  /// R = R(e) V: world <- principal frame of rigid body `body` (identity for the ground, body -1).
  Eigen::Matrix3d rotation(int body, const Eigen::VectorXd& q) const;
  /// World position at (q, t), velocity dp/dt = J v + p_t and bias (what d2p/dt2 has besides J a: Jdot v + p_tt)
  /// of a point (3 each); p_t and p_tt are nonzero for a moving ground point only.
  Eigen::Vector3d position3(const PointSpec3& p, const Eigen::VectorXd& q, double t) const;
  Eigen::Vector3d velocity3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const;
  Eigen::Vector3d bias3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const;
  /// The same with the body's rotation R (= rotation(p.body, q)) already at hand.
  Eigen::Vector3d position3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::Matrix3d& R, double t) const;
  Eigen::Vector3d velocity3(const PointSpec3& p, const Eigen::VectorXd& v, const Eigen::Matrix3d& R, double t) const;
  Eigen::Vector3d bias3(const PointSpec3& p, const Eigen::VectorXd& v, const Eigen::Matrix3d& R, double t) const;
  /// Explicit time derivative p_t (3): 0 but for a moving ground point.
  Eigen::Vector3d rate3(const PointSpec3& p, double t) const;
  /// Row `row` of B += weight^T J (J = dp/dv = [I, -R [l]x]).
  void add_jacobian3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::Vector3d& weight, JacobianSink& out,
                     int row) const;
  /// Q += J^T force (a world force at the point: the force and its moment about the principal axes).
  void add_force3(const PointSpec3& p, const Eigen::VectorXd& q, const Eigen::Vector3d& force,
                  Eigen::Ref<Eigen::VectorXd> Q) const;
  /// The angular velocity of a body in the world frame (0 for the ground).
  Eigen::Vector3d angular_velocity(int body, const Eigen::VectorXd& q, const Eigen::VectorXd& v) const;

  int find_body(const std::string& name) const;  // -1 if absent

  /// Resolves a PointRef; throws SceneError at `path`.
  PointSpec point(const desc::PointRef& ref, const FieldPath& path) const;
  /// Index of a body's angle in q, -1 for "" or "ground"; throws SceneError for a particle.
  int angle_index(const std::string& body, const FieldPath& path) const;

  /// World position of a point (2) at (q, t).
  Eigen::Vector2d position(const PointSpec& p, const Eigen::VectorXd& q, double t) const;
  /// World velocity dp/dt = J v + p_t (2); p_t is nonzero for a moving ground point only.
  Eigen::Vector2d velocity(const PointSpec& p, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const;
  /// Explicit time derivative p_t (2): 0 but for a moving ground point.
  Eigen::Vector2d rate(const PointSpec& p, double t) const;
  /// Everything in d2p/dt2 but J a: Jdot v + p_tt (2) (p_tt for a moving ground point only).
  Eigen::Vector2d bias(const PointSpec& p, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const;
  /// Row `row` of B += weight^T J: adds the point Jacobian weighted by a 2-vector.
  void add_jacobian(const PointSpec& p, const Eigen::VectorXd& q, const Eigen::Vector2d& weight, JacobianSink& out,
                    int row) const;
  /// Q += J^T force.
  void add_force(const PointSpec& p, const Eigen::VectorXd& q, const Eigen::Vector2d& force,
                 Eigen::Ref<Eigen::VectorXd> Q) const;
};

/// A constraint element: `rows()` consecutive rows of Phi and B.
class ConstraintElement {
 public:
  virtual ~ConstraintElement() = default;
  virtual int rows() const = 0;
  virtual bool nonholonomic() const { return false; }
  virtual bool rheonomic() const { return false; }
  virtual void phi(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t,
                   Eigen::Ref<Eigen::VectorXd> out) const = 0;
  /// Adds the element's entries of B (rows 0 .. rows()-1) to `out`.
  virtual void jacobian(const Eigen::VectorXd& q, double t, JacobianSink& out) const = 0;
  virtual void phi_t(const Eigen::VectorXd&, double, Eigen::Ref<Eigen::VectorXd> out) const {
    out.setZero();
  }
  virtual void g(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t,
                 Eigen::Ref<Eigen::VectorXd> out) const = 0;
};

/// A force element: adds to Q and to the potential energy.
class ForceElement {
 public:
  virtual ~ForceElement() = default;
  virtual void add(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t,
                   Eigen::Ref<Eigen::VectorXd> Q) const = 0;
  virtual double potential(const Eigen::VectorXd& q, double t) const = 0;
  virtual bool conservative() const { return true; }
};

// spatial.cpp: the elements of a spatial scene (rigid bodies).
std::shared_ptr<const ConstraintElement> make_spatial_constraint(const Layout& layout, const desc::Constraint& c,
                                                                 const FieldPath& path);
std::shared_ptr<const ForceElement> make_spatial_force(const Layout& layout, const desc::Force& f, const FieldPath& path);

std::shared_ptr<const ConstraintElement> make_constraint(const Layout& layout,
                                                         const desc::Constraint& c,
                                                         const FieldPath& path);
std::shared_ptr<const ForceElement> make_force(const Layout& layout, const desc::Force& f,
                                               const FieldPath& path);

}  // namespace stagger::scene_model
