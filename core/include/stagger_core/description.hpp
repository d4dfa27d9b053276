// A plain C++ description of a scene: the numeric core's input. It mirrors proto/scene.proto field
// by field (same names, same defaults: an unset field reads as 0, "" or empty), so SceneError paths
// name the scene file's fields. Where the model tells an unset message from a default one
// (PointRef.at, Event.when_angle_crosses) the field is a std::optional; the solver settings are
// optional as in the .proto. scene_io's describe() fills it from a parsed scene.
#pragma once

#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "stagger_core/scene_error.hpp"

namespace stagger::scene_model {

namespace desc {

/// A point or vector; z only in spatial scenes (a planar scene that sets it is a SceneError).
struct Vec2 {
  double x = 0.0;
  double y = 0.0;
  double z = 0.0;
};

/// Inertia about the centre of mass, body frame (kg m^2).
struct Inertia {
  double xx = 0.0, yy = 0.0, zz = 0.0, xy = 0.0, xz = 0.0, yz = 0.0;
};

/// Orientation, world <- body: a quaternion (scalar first) or a rotation about an axis (world frame).
struct Quaternion {
  double w = 0.0, x = 0.0, y = 0.0, z = 0.0;
};
struct AxisAngle {
  Vec2 axis;
  double angle = 0.0;
};

/// A point mass: coordinates (x, y).
struct Particle {
  double mass = 0.0;  // kg, > 0
};

/// A rigid body turning about a fixed pivot: one coordinate, its angle (rad, from +x).
struct Rotor {
  double inertia = 0.0;  // kg m^2 about the pivot, > 0
  Vec2 pivot;            // m, world frame
  double mass = 0.0;     // kg, only for gravity (0: balanced rotor)
  Vec2 com;              // m, centre of mass in the rotor frame
};

/// A planar rigid body: coordinates (x, y, angle) of its centre of mass (or (angle, x, y)).
struct PlanarBody {
  double mass = 0.0;         // kg, > 0
  double inertia = 0.0;      // kg m^2 about the centre of mass, > 0
  bool angle_first = false;  // coordinates (angle, x, y) instead of (x, y, angle)
};

/// A spatial rigid body: coordinates (x, y, z, e0, e1, e2, e3), velocities (vx, vy, vz, w1, w2, w3);
/// docs/method.md 2.3. Its initial state is given here (Body.initial_* stay empty).
struct RigidBody {
  double mass = 0.0;
  Inertia inertia;
  Vec2 position;                           // m, centre of mass (world)
  std::optional<Quaternion> orientation;   // unset (and no axis_angle): the identity
  std::optional<AxisAngle> axis_angle;
  Vec2 velocity;                           // m/s, centre of mass (world)
  Vec2 angular_velocity;                   // rad/s, body frame
};

/// A named point fixed in a body, in the body frame (m).
struct Point {
  std::string name;
  Vec2 local;
};

struct Body {
  std::string name;
  std::variant<std::monostate, Particle, Rotor, PlanarBody, RigidBody> kind;  // monostate: no kind set
  std::vector<Point> points;
  std::vector<std::string> coordinate_names;  // one per coordinate, or none (defaults)
  std::vector<std::string> velocity_names;
  std::vector<double> initial_position;       // one per coordinate, or none (0)
  std::vector<double> initial_velocity;
  std::string subsystem;  // "" : none (stagger_core/subsystems.hpp)
};

/// A world point that moves on a prescribed path: x(t), y(t) (and z(t) in a spatial scene) as expressions of t
/// (m; stagger_core/expression.hpp). An empty string is 0.
struct Vec2Expression {
  std::string x;
  std::string y;
  std::string z;
};

/// A point on a body or in the ground. body "" or "ground": the world point `at`, or the moving world
/// point `at_t` (not both).
struct PointRef {
  std::string body;
  std::string point;
  std::optional<Vec2> at;              // set or not, as in the scene file (a body point must not set it)
  std::optional<Vec2Expression> at_t;  // a ground point on a path (the rows that use it are rheonomic)
};

/// Pin joint: Phi = p_a - p_b (2 rows, m). Spatial: p_a - p_b (3 rows) and the axes kept parallel (2 rows).
struct Revolute {
  PointRef a;
  PointRef b;
  std::optional<Vec2> axis_a;  // spatial scenes: required (body a's frame; world for the ground)
  std::optional<Vec2> axis_b;
};

/// Spatial ball joint: Phi = p_a - p_b (3 rows, m).
struct Spherical {
  PointRef a;
  PointRef b;
};

/// Spatial joints with a frame on each side (proto/scene.proto): prismatic 5 rows, cylindrical 4, fixed 6.
struct Prismatic {
  PointRef a, b;
  Vec2 axis_a, axis_b, normal_a, normal_b;
};
struct Cylindrical {
  PointRef a, b;
  Vec2 axis_a, axis_b;
};
struct Fixed {
  PointRef a, b;
  Vec2 axis_a, axis_b, normal_a, normal_b;
};
/// Spatial: Phi = (R_a n) . (p_b - p_a) (1 row).
struct PointOnPlane {
  PointRef a, b;
  Vec2 normal;
};
/// Spatial: Phi = wrap(angle from R_a normal_a to R_b normal_b about R_a axis_a - f(t)) (1 row, rad).
struct DrivenRotation {
  std::string body_a, body_b;
  Vec2 axis_a, normal_a, normal_b;
  std::string expression;
};
/// Planar or spatial: Phi = (R_a axis_a / |axis_a|) . (p_b - p_a) - f(t) (1 row, m).
struct DrivenTranslation {
  PointRef a, b;
  Vec2 axis_a;
  std::string expression;
};

/// Spatial universal joint: p_a - p_b (3 rows) and (R_a axis_a) . (R_b axis_b) = 0 (1 row).
struct Universal {
  PointRef a;
  PointRef b;
  Vec2 axis_a;
  Vec2 axis_b;
};

/// Slider: the point stays on a line (1 row, m), fixed in the ground or, with line_body, in that body's
/// frame (line_point and direction then in the body frame). Phi = nrm . (p - p0).
struct PointOnLine {
  PointRef point;
  Vec2 line_point;
  Vec2 direction;
  std::string line_body;  // "" or "ground": a ground line
};

/// Distance: squared Phi = |p_a - p_b|^2 - L^2 (m^2); scaled Phi = (|p_a - p_b|^2 - L^2)/(2L) (m).
struct Distance {
  enum class Form { squared = 0, scaled = 1 };
  PointRef a;
  PointRef b;
  double length = 0.0;
  Form form = Form::squared;
};

/// Angle lock: Phi = angle(body_b) - angle(body_a) - angle (rad).
struct AngleLock {
  std::string body_a;
  std::string body_b;
  double angle = 0.0;
};

/// Driven angle: Phi = angle(body_b) - angle(body_a) - f(t),
/// f(t) = sum_i poly[i] t^i + amplitude sin(omega t + phase) (rad), or f(t) = expression (not both).
struct DrivenAngle {
  std::string body_a;
  std::string body_b;
  std::vector<double> poly;
  double amplitude = 0.0;
  double omega = 0.0;
  double phase = 0.0;
  std::string expression;  // "" : the polynomial and sine
};

/// Knife edge (nonholonomic), planar bodies only: Phi = -sin(theta) xd + cos(theta) yd (m/s).
struct KnifeEdge {
  std::string body;
};

struct Constraint {
  std::string name;
  std::variant<std::monostate, Revolute, PointOnLine, Distance, AngleLock, DrivenAngle, KnifeEdge, Spherical, Universal,
               Prismatic, Cylindrical, Fixed, PointOnPlane, DrivenRotation, DrivenTranslation>
      kind;
  bool inactive = false;  // released at the start; an event can add it
};

/// Uniform gravity: acceleration g (m/s^2) on every body's mass.
struct Gravity {
  Vec2 g;
};

/// Constant force (N, world frame) at a point.
struct PointForce {
  PointRef point;
  Vec2 force;
};

/// Constant torque (N m) on a body: planar `torque`; spatial `moment` (world frame, or the body's).
struct Torque {
  std::string body;
  double torque = 0.0;
  Vec2 moment;
  bool body_frame = false;
};

/// Spatial rotational spring-damper about an axis (proto/scene.proto).
struct RotationalSpring {
  std::string body_a, body_b;
  Vec2 axis_a, normal_a, normal_b;
  double stiffness = 0.0, damping = 0.0, rest_angle = 0.0;
};

/// Linear spring-damper between two points.
struct Spring {
  PointRef a;
  PointRef b;
  double stiffness = 0.0;    // N/m
  double damping = 0.0;      // N s/m
  double rest_length = 0.0;  // m
};

/// Torsional spring-damper on the relative angle angle(body_b) - angle(body_a).
struct TorsionalSpring {
  std::string body_a;
  std::string body_b;
  double stiffness = 0.0;   // N m/rad
  double damping = 0.0;     // N m s/rad
  double rest_angle = 0.0;  // rad
};

struct Force {
  std::string name;
  std::variant<std::monostate, Gravity, PointForce, Torque, Spring, TorsionalSpring, RotationalSpring> kind;
  bool inactive = false;  // off at the start; an event can add it
};

/// Fires once, after the first committed step across which angle(body_b) - angle(body_a) - value
/// changes sign.
struct AngleCrossing {
  std::string body_a;
  std::string body_b;
  double value = 0.0;  // rad
};

/// A change of the constraint set (and of the forces) at run time.
struct Event {
  std::string name;
  std::optional<AngleCrossing> when_angle_crosses;  // required: unset is a SceneError
  std::vector<std::string> add_constraints;
  std::vector<std::string> release_constraints;
  std::vector<std::string> add_forces;
  std::vector<std::string> remove_forces;
};

/// Solver settings, each optional as in the .proto (the coordinator resolves the defaults).
struct Solver {
  std::optional<double> step;               // h (s)
  std::optional<double> end_time;           // s
  std::optional<double> output_interval;    // s
  std::optional<std::string> constraint_solver;
  std::optional<double> eps;
  std::optional<double> tol;
  std::optional<int> max_passes;
  std::optional<int> predictor;
  std::optional<double> initial_tolerance;
  std::optional<double> gamma;
  std::optional<double> alpha;
  std::optional<double> beta;
  std::optional<double> max_violation;
  std::optional<std::string> iteration;
};

/// Consistent initial values from a partial specification: the coordinates named in `keep` hold their
/// given values, the others are solved for (Phi(q, 0) = 0, then B v + dPhi/dt = 0, min-norm).
struct Assemble {
  std::vector<std::string> keep;  // coordinate names
};

struct Scene {
  std::string name;
  std::string description;
  std::vector<Body> bodies;
  std::vector<Constraint> constraints;
  std::vector<Force> forces;
  Solver solver;
  std::vector<Event> events;
  std::optional<Assemble> assemble;  // set or not, as in the scene file
};

}  // namespace desc

using SceneDescription = desc::Scene;

}  // namespace stagger::scene_model
