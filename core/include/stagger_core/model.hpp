// The shared model ("the common module that generates B"): from a scene it evaluates
// M, Q(q, v, t), Phi(q, v, t), B(q, t), dPhi/dt and g, as Park and Chiou (1988) write them:
//   M qdd + B^T lambda = Q                      (sign of Eqs. 23, 25; penalty lambda = +Phi/eps)
//   holonomic rows:    Phi(q, t),   B = dPhi/dq, Phi_dd = B qdd + g,  g = Bdot qd + dPhi_t/dq qd + Phi_tt
//   nonholonomic rows: Phi = A(q) qd, B = A,     Phi_d  = B qdd + g,  g = (d(A qd)/dq) qd
// The scene's elements (every body, row and force, once) are built once and never change; they are
// shared by every copy of a Model. What changes at run time is the active set (ActiveSet: which
// constraints and forces are on), a value beside them that events change between steps
// (set_active), as MuJoCo keeps eq_active beside eq_active0. Every const function is thread-safe.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include "stagger_core/description.hpp"

namespace stagger::scene_model {

class ConstraintElement;
class ForceElement;
struct Layout;
struct BodyInfo;

/// Which of the scene's constraints and forces are on, one flag each in the scene's order: the
/// run-time data of a model. A value: saved and restored as it is (checkpoints, a step's rollback).
struct ActiveSet {
  std::vector<bool> constraints;
  std::vector<bool> forces;
  bool operator==(const ActiveSet&) const = default;
};

class Model {
 public:
  /// Validates and builds. Throws SceneError naming the element and field.
  explicit Model(const SceneDescription& scene);

  /// Number of velocities: the size of v, a, Q, f = B^T lambda, M and of B's rows; also the number of
  /// coordinates in a planar scene.
  int n() const { return n_; }
  /// Number of coordinates, the size of q: n() but for the quaternions of rigid bodies (7 coordinates, 6
  /// velocities each).
  int nq() const { return nq_; }
  int m() const { return m_; }  ///< number of active constraint rows

  // ---- the configuration space (docs/method.md 2.3): q lives in R^n in a planar scene, in a product of
  // R^3 x S^3 per rigid body in a spatial one; a velocity-sized increment moves it. ----
  /// True for a spatial scene (its rigid bodies' orientations are unit quaternions).
  bool spatial() const;
  /// out = q (+) d: q + d on the Euclidean coordinates; e <- e * exp(V d_w / 2) on a rigid body's quaternion
  /// (d_w about its principal axes), then normalized. out may be q. Planar: exactly out = q + d.
  void integrate(const Eigen::VectorXd& q, const Eigen::VectorXd& d, Eigen::VectorXd& out) const;
  /// The increment d (n) with q0 (+) d = q1: q1 - q0, and the rotation vector of e0^-1 e1 on the quaternions.
  Eigen::VectorXd difference(const Eigen::VectorXd& q1, const Eigen::VectorXd& q0) const;
  /// dq/dt (nq) for the velocity v: v itself in a planar scene; de/dt = e * (0, V w) / 2 on a quaternion.
  Eigen::VectorXd coordinate_rate(const Eigen::VectorXd& q, const Eigen::VectorXd& v) const;
  /// The index in q of the coordinate whose rate velocity i is (i in a planar scene); -1 for an angular
  /// velocity of a rigid body.
  int velocity_coordinate(int i) const;
  /// Normalizes every quaternion of q (after a linear combination of configurations). Planar: nothing.
  void normalize(Eigen::VectorXd& q) const;

  /// diag(M) (n) and diag(M^-1) (n): M is diagonal for particles, rotors and planar bodies, and for rigid
  /// bodies, whose angular velocities are about their principal axes (diag(m, m, m, J1, J2, J3)).
  const Eigen::VectorXd& mass() const { return elements_->mass; }
  const Eigen::VectorXd& inv_mass() const { return elements_->inv_mass; }

  /// Applied forces Q(q, v, t) (n), springs and dampers included, and for a rigid body the gyroscopic
  /// moment -w x (J w).
  Eigen::VectorXd Q(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const;
  /// Phi (m): holonomic rows Phi(q, t); nonholonomic rows A(q) v.
  Eigen::VectorXd phi(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const;
  /// The same into `out` (resized to m; no allocation once it has that size): the stepper's per-pass test.
  void phi_into(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t, Eigen::VectorXd& out) const;
  /// B (m x n): dPhi/dq for holonomic rows, dPhi/dv for nonholonomic rows.
  Eigen::MatrixXd B(const Eigen::VectorXd& q, double t) const;
  /// B as a sparse matrix (m x n), for large scenes.
  Eigen::SparseMatrix<double> B_sparse(const Eigen::VectorXd& q, double t) const;
  /// The same into a caller's workspace that keeps B's sparsity pattern: while the elements write the same
  /// entries in the same order (the same active rows), the values are summed in place, in the order the
  /// triplets of B_sparse sum them (the same matrix bit for bit), with no allocation.
  class SparseWorkspace {
   public:
    const Eigen::SparseMatrix<double>& matrix() const { return B_; }
    /// How many times the pattern was made (the first call, and each change of it).
    int builds() const { return builds_; }

   private:
    friend class Model;
    Eigen::SparseMatrix<double> B_;
    std::vector<int> row_, col_;  // the entries in the order the elements write them
    std::vector<int> slot_;       // where each lands in B_'s values
    int builds_ = 0;
  };
  const Eigen::SparseMatrix<double>& B_sparse(const Eigen::VectorXd& q, double t, SparseWorkspace& ws) const;
  /// Explicit time derivative dPhi/dt (m); zero for scleronomic and nonholonomic rows.
  Eigen::VectorXd phi_t(const Eigen::VectorXd& q, double t) const;
  /// Convective term g (m): Phi_dd = B a + g (holonomic), Phi_d = B a + g (nonholonomic).
  Eigen::VectorXd g(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const;

  /// Row kinds (m): true where the row is nonholonomic.
  const std::vector<bool>& nonholonomic_rows() const { return nonholonomic_; }
  bool has_nonholonomic() const;

  /// Energy: 1/2 v^T M v, and the potential of gravity, constant loads and springs.
  double kinetic_energy(const Eigen::VectorXd& v) const;
  double potential_energy(const Eigen::VectorXd& q, double t) const;
  /// True when no damper, no driven (rheonomic) constraint and no spring to a moving ground point does work:
  /// energy is conserved.
  bool conservative() const { return conservative_; }

  const std::vector<std::string>& coordinate_names() const { return elements_->coordinate_names; }
  const std::vector<std::string>& velocity_names() const { return elements_->velocity_names; }
  const std::vector<std::string>& row_names() const { return row_names_; }

  /// The scene's initial state (nq and n): the bodies' initial_position and initial_velocity, or, with the
  /// scene's `assemble`, the consistent state solved from the coordinates it keeps (docs/method.md 2.1).
  const Eigen::VectorXd& initial_q() const { return elements_->initial_q; }
  const Eigen::VectorXd& initial_v() const { return elements_->initial_v; }

  // ---- the active set: constraints and forces an event adds or releases ----
  /// All rows of the scene, active or not (names for the outputs), and for each active row its
  /// index among them (m).
  const std::vector<std::string>& all_row_names() const { return elements_->all_row_names; }
  const std::vector<int>& active_row_ids() const { return row_ids_; }
  /// The active set now, and the scene's at the start (its `inactive` flags).
  const ActiveSet& active() const { return active_; }
  const ActiveSet& initial_active() const { return elements_->initial_active; }
  /// Switches to `active` (between steps): the rows and forces evaluated from now on. The elements
  /// stay as they are. Throws std::invalid_argument for a set of the wrong size.
  void set_active(const ActiveSet& active);
  /// The active set with constraints and forces (by name) switched on or off. Throws SceneError
  /// for an unknown name.
  ActiveSet changed(const std::vector<std::string>& add_constraints, const std::vector<std::string>& release_constraints,
                    const std::vector<std::string>& add_forces, const std::vector<std::string>& remove_forces) const;
  bool has_constraint(const std::string& name) const;
  bool has_force(const std::string& name) const;
  /// Index of a body's angle in q; -1 for "" or "ground". Throws SceneError (at `path`) otherwise.
  int angle_coordinate(const std::string& body, const FieldPath& path) const;
  /// World position (m, 2) at (q (n), t) of a point as the scene names it: a body's named point, the body's
  /// origin (point "": a rotor's pivot, a planar body's or particle's centre of mass) or a ground point
  /// (`at`, or `at_t` at time t); the same point kinematics as Phi and B. Throws SceneError (at `path`) for an
  /// unknown body or point, or an expression that does not parse.
  Eigen::Vector2d point_position(const desc::PointRef& point, const Eigen::VectorXd& q, double t,
                                 const FieldPath& path = {}) const;
  /// A rigid body's angular velocity in the world frame (rad/s, 3), from v about its principal axes. Throws
  /// SceneError for an unknown name or a body that is not rigid.
  Eigen::Vector3d angular_velocity(const std::string& body, const Eigen::VectorXd& q, const Eigen::VectorXd& v) const;
  /// The same in a spatial scene (m, 3): a rigid body's named point or centre of mass (point ""), or a
  /// ground point `at` or `at_t` (at t). In a planar scene (x, y, 0).
  Eigen::Vector3d point_position3(const desc::PointRef& point, const Eigen::VectorXd& q, double t,
                                  const FieldPath& path = {}) const;

 private:
  /// B's entries as the elements write them, in order (duplicates not yet summed).
  std::vector<Eigen::Triplet<double>> jacobian_triplets(const Eigen::VectorXd& q, double t) const;
  struct ConstraintEntry {
    std::string name;
    std::shared_ptr<const ConstraintElement> element;
    int first_row = 0;  // among all rows
  };
  struct ForceEntry {
    std::string name;
    std::shared_ptr<const ForceElement> element;
  };
  // Everything of the scene, built once and shared by every copy (never changed).
  struct Elements {
    std::shared_ptr<const Layout> layout;
    std::vector<ConstraintEntry> constraints;
    std::vector<ForceEntry> forces;
    ActiveSet initial_active;
    Eigen::VectorXd mass, inv_mass, initial_q, initial_v;
    std::vector<std::string> coordinate_names, velocity_names, all_row_names;
    bool has_events = false;
  };
  void require_state(const char* where, const Eigen::VectorXd& q) const;
  void require_velocity(const char* where, const Eigen::VectorXd& v) const;
  void add_gyroscopic(const Eigen::VectorXd& v, Eigen::VectorXd& Q) const;  // spatial.cpp
  // spatial.cpp: a rigid body's mass, names and initial state.
  static void rigid_body_state(const desc::Body& body, const BodyInfo& info, const FieldPath& path, Elements& e);
  void rebuild();
  void assemble(const desc::Assemble& assemble);  // assemble.cpp: the initial state from a partial one  // the active lists and row bookkeeping from the active set

  std::shared_ptr<const Elements> elements_;
  int n_ = 0, nq_ = 0;
  // ---- the active set and what follows from it ----
  ActiveSet active_;
  std::vector<std::shared_ptr<const ConstraintElement>> constraints_;  // active
  std::vector<int> row_offset_;
  std::vector<std::shared_ptr<const ForceElement>> forces_;  // active
  int m_ = 0;
  std::vector<bool> nonholonomic_;
  bool conservative_ = true;
  std::vector<std::string> row_names_;
  std::vector<int> row_ids_;
};

/// Above this many rows the solvers and the initial state use sparse matrices (S = B M^-1 B^T is
/// banded for a chain); at or below it, dense ones.
inline constexpr int kDenseMaxRows = 64;

/// Consistent initial accelerations and multipliers (METHOD.md section 1): the index-1 system
/// [M B^T; B 0][a; lambda] = [Q; -g], min-norm lambda where B is rank deficient.
struct InitialState {
  Eigen::VectorXd a;       // n
  Eigen::VectorXd lambda;  // m
};
InitialState consistent_initial_state(const Model& model, const Eigen::VectorXd& q,
                                      const Eigen::VectorXd& v, double t);

/// The velocity after a perfectly plastic impact on the active rows (an event that added rows, in an
/// error-controlled run; docs/method.md 5.12): dv = -M^-1 B^T mu with S mu = B v + dPhi/dt (min-norm
/// where S is rank deficient), so that B (v + dv) + dPhi/dt = 0; returns dv (n).
Eigen::VectorXd impact_velocity_change(const Model& model, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t);

/// q moved onto the holonomic rows, Phi(q, t) = 0, by Newton steps along M^-1 B^T on the configuration space:
/// q (+)= -M^-1 B^T mu with S mu = Phi (the nonholonomic rows' entries 0; min-norm where S is singular), until
/// max |Phi| <= tol or after `iterations`; returns the max |Phi| of the holonomic rows at the end.
double project_position(const Model& model, Eigen::VectorXd& q, double t, double tol, int iterations);

/// The velocity-level violation of the holonomic rows, B v + dPhi/dt (m, each in its row's unit per
/// second); 0 in the nonholonomic rows, whose Phi is already at the velocity level. Dense B up to
/// kDenseMaxRows rows, sparse above.
/// `ws`, where given, keeps the sparse B's pattern from call to call.
Eigen::VectorXd constraint_rate(const Model& model, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t,
                                Model::SparseWorkspace* ws = nullptr);

/// The rank of B(q, t) (dense; singular values above 1e-9 of the largest): m for independent rows, less where
/// they depend on each other (Bricard's linkage: 29 of 30 everywhere).
int constraint_rank(const Model& model, const Eigen::VectorXd& q, double t);

/// S = B M^-1 B^T (m x m).
Eigen::MatrixXd schur(const Model& model, const Eigen::MatrixXd& B);

}  // namespace stagger::scene_model
