// Internal: body layout, point kinematics and the element interfaces of the model.
#pragma once

#include <map>
#include <unordered_map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "stagger_core/description.hpp"

namespace stagger::scene_model {

/// Where a constraint element writes its entries of B: a dense block or sparse triplets.
/// Rows are the element's own (0 .. rows()-1); the sink adds the element's first row.
class JacobianSink {
 public:
  virtual ~JacobianSink() = default;
  virtual void add(int row, int col, double value) = 0;
  int row0 = 0;
};

enum class BodyKind { particle, rotor, planar };

struct BodyInfo {
  std::string name;
  BodyKind kind;
  int offset = 0;  // index of the body's first coordinate in q
  int ndof = 0;    // particle 2 (x, y), rotor 1 (angle), planar 3 (x, y, angle)
  int ix = -1, iy = -1, ith = -1;  // indices of x, y and the angle in q (-1: none)
  double mass = 0.0;
  double inertia = 0.0;
  Eigen::Vector2d pivot = Eigen::Vector2d::Zero();  // rotor
  Eigen::Vector2d com = Eigen::Vector2d::Zero();    // rotor, body frame
  std::map<std::string, Eigen::Vector2d> points;     // body frame
};

/// A point resolved against the layout: body -1 is the ground, `local` then a world point.
struct PointSpec {
  int body = -1;
  Eigen::Vector2d local = Eigen::Vector2d::Zero();
};

struct Layout {
  std::vector<BodyInfo> bodies;
  std::unordered_map<std::string, int> body_index;  // name -> index in bodies
  int n = 0;

  int find_body(const std::string& name) const;  // -1 if absent

  /// Resolves a PointRef; throws SceneError at `path`.
  PointSpec point(const desc::PointRef& ref, const FieldPath& path) const;
  /// Index of a body's angle in q, -1 for "" or "ground"; throws SceneError for a particle.
  int angle_index(const std::string& body, const FieldPath& path) const;

  /// World position of a point (2).
  Eigen::Vector2d position(const PointSpec& p, const Eigen::VectorXd& q) const;
  /// World velocity J v (2).
  Eigen::Vector2d velocity(const PointSpec& p, const Eigen::VectorXd& q, const Eigen::VectorXd& v) const;
  /// Convective acceleration Jdot v (2).
  Eigen::Vector2d bias(const PointSpec& p, const Eigen::VectorXd& q, const Eigen::VectorXd& v) const;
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
  virtual double potential(const Eigen::VectorXd& q) const = 0;
  virtual bool conservative() const { return true; }
};

std::shared_ptr<const ConstraintElement> make_constraint(const Layout& layout,
                                                         const desc::Constraint& c,
                                                         const FieldPath& path);
std::shared_ptr<const ForceElement> make_force(const Layout& layout, const desc::Force& f,
                                               const FieldPath& path);

}  // namespace stagger::scene_model
