// Unit tests of the spatial model (core/src/spatial.cpp): rigid bodies on the configuration space
// R^3 x S^3, their joints and forces. References: central differences on the configuration space (the
// increment d moves q by Model::integrate, so dPhi/dd = B, the velocity Jacobian), closed forms written out
// here from proto/scene.proto (rotation matrices from the quaternion by the textbook formula, Euler's
// equations with the full inertia tensor in the body frame), and the scene text.
//
// Finite-difference error model: as in model_test.cpp, a central difference with step 1e-6 has error
// ~1e-9 of the scale for the O(1..10) values here; the tolerance is 1e-8 (1 + scale).
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/model.hpp"
#include "test_support.hpp"

namespace stagger::scene_model {
namespace {

using Eigen::Matrix3d;
using Eigen::MatrixXd;
using Eigen::Vector3d;
using Eigen::VectorXd;

constexpr double kFdStep = 1e-6;
constexpr double kFdRel = 1e-8;

Model model_from_text(const std::string& text) { return Model(parse_scene(text, "inline.pbtxt").description()); }

double max_abs(const MatrixXd& x) { return x.size() == 0 ? 0.0 : x.cwiseAbs().maxCoeff(); }

// Two rigid bodies, one with a full (non-diagonal) inertia tensor, so that the principal frame differs from
// the body frame.
const char* const kBodies = R"pb(
bodies {
  name: "a"
  rigid { mass: 2 inertia { xx: 0.3 yy: 0.2 zz: 0.25 xy: 0.02 xz: -0.01 yz: 0.03 } }
  points { name: "p" local { x: 0.3 y: -0.1 z: 0.2 } }
  points { name: "q" local { x: -0.2 y: 0.4 z: 0.1 } }
}
bodies {
  name: "b"
  rigid { mass: 1.5 inertia { xx: 0.1 yy: 0.12 zz: 0.08 } }
  points { name: "p" local { x: 0.1 y: 0.2 z: -0.3 } }
}
)pb";

struct JointCase {
  std::string name;
  std::string constraint;  // scene text of the constraints
  int rows;
  bool rheonomic = false;  // a driver: dPhi/dt and the time terms of g are not zero
};

void PrintTo(const JointCase& c, std::ostream* os) { *os << c.name; }

std::vector<JointCase> joint_cases() {
  return {
      {"SphericalBetweenBodies", R"pb(constraints { name: "j" spherical { a { body: "a" point: "p" } b { body: "b" point: "p" } } })pb", 3},
      {"SphericalToGround", R"pb(constraints { name: "j" spherical { a { body: "a" point: "q" } b { at { x: 0.1 y: 0.2 z: 0.3 } } } })pb", 3},
      {"RevoluteBetweenBodies",
       R"pb(constraints { name: "j" revolute { a { body: "a" point: "p" } b { body: "b" point: "p" } axis_a { x: 1 y: 2 z: 3 } axis_b { y: 1 } } })pb",
       5},
      {"RevoluteToGround",
       R"pb(constraints { name: "j" revolute { a { at { x: -0.3 z: 0.5 } } b { body: "b" point: "p" } axis_a { z: 1 } axis_b { x: 1 z: 1 } } })pb",
       5},
      {"UniversalBetweenBodies",
       R"pb(constraints { name: "j" universal { a { body: "a" point: "q" } b { body: "b" } axis_a { x: 1 } axis_b { y: 1 z: 0.5 } } })pb",
       4},
      {"PrismaticBetweenBodies",
       R"pb(constraints { name: "j" prismatic { a { body: "a" point: "p" } b { body: "b" point: "p" } axis_a { x: 1 y: 1 } axis_b { z: 2 } normal_a { z: 1 } normal_b { x: 1 y: 0.5 } } })pb",
       5},
      {"CylindricalToGround",
       R"pb(constraints { name: "j" cylindrical { a { at { x: 0.2 } } b { body: "b" point: "p" } axis_a { y: 1 } axis_b { x: 1 y: -1 z: 0.3 } } })pb",
       4},
      {"FixedBetweenBodies",
       R"pb(constraints { name: "j" fixed { a { body: "a" point: "q" } b { body: "b" } axis_a { x: 1 } axis_b { z: 1 } normal_a { y: 1 } normal_b { x: 1 z: 0.2 } } })pb",
       6},
      {"PointOnPlane",
       R"pb(constraints { name: "j" point_on_plane { a { body: "a" point: "p" } b { body: "b" point: "p" } normal { x: 0.3 y: -1 z: 0.4 } } })pb", 1},
      {"PointOnLineOfABody",
       R"pb(constraints { name: "j" point_on_line { point { body: "b" point: "p" } line_body: "a" line_point { x: 0.1 z: -0.2 } direction { x: 1 y: 2 z: -1 } } })pb",
       2},
      {"PointOnAGroundLine",
       R"pb(constraints { name: "j" point_on_line { point { body: "a" point: "q" } line_point { x: 0.1 z: -0.2 } direction { z: 1 } } })pb", 2},
      {"DrivenTranslation",
       R"pb(constraints { name: "j" driven_translation { a { body: "a" point: "q" } b { body: "b" } axis_a { y: 1 z: 1 } expression: "0.2*sin(3*t) + t^2" } })pb",
       1, true},
      {"DrivenRotationBetweenBodies",
       R"pb(constraints { name: "j" driven_rotation { body_a: "a" body_b: "b" axis_a { x: 1 y: 0.2 } normal_a { y: 1 } normal_b { z: 1 x: 0.5 } expression: "2*t + 0.1*cos(5*t)" } })pb",
       1, true},
      {"DrivenRotationToGround",
       R"pb(constraints { name: "j" driven_rotation { body_b: "a" axis_a { z: 1 } normal_a { x: 1 } normal_b { x: 1 y: 1 } expression: "atan(t)" } })pb",
       1, true},
      {"DistanceSquared",
       R"pb(constraints { name: "j" distance { a { body: "a" point: "q" } b { body: "b" point: "p" } length: 0.7 } })pb", 1},
      {"SphericalToAMovingGroundPoint",
       R"pb(constraints { name: "j" spherical { a { body: "a" point: "q" } b { at_t { x: "0.2*sin(3*t)" y: "t^2" z: "0.1 + 0.3*cos(2*t)" } } } })pb",
       3, true},
      {"RevoluteOnAMovingGroundPoint",
       R"pb(constraints { name: "j" revolute { a { at_t { x: "0.5*t" z: "exp(-t)" } } b { body: "b" point: "p" } axis_a { z: 1 } axis_b { x: 1 z: 1 } } })pb",
       5, true},
      {"CylindricalOnAMovingGroundPoint",
       R"pb(constraints { name: "j" cylindrical { a { at_t { x: "0.2*cos(4*t)" y: "0.1*t" z: "-0.3" } } b { body: "b" point: "p" } axis_a { y: 1 } axis_b { x: 1 y: -1 z: 0.3 } } })pb",
       4, true},
      {"PointOnPlaneOfABodyAMovingGroundPoint",
       R"pb(constraints { name: "j" point_on_plane { a { body: "a" point: "p" } b { at_t { x: "sin(t)" y: "0.4" z: "t^3" } } normal { x: 0.3 y: -1 z: 0.4 } } })pb",
       1, true},
      {"AMovingGroundPointOnALineOfABody",
       R"pb(constraints { name: "j" point_on_line { point { at_t { x: "asin(0.1*sin(10*t))" y: "0.3" z: "t" } } line_body: "b" line_point { x: 0.1 } direction { x: 1 y: 2 z: -1 } } })pb",
       2, true},
      {"DistanceToAMovingGroundPoint",
       R"pb(constraints { name: "j" distance { a { body: "a" point: "p" } b { at_t { x: "1 + 0.2*sin(5*t)" y: "-1" z: "0.5*t" } } length: 1.3 } })pb",
       1, true},
      {"DistanceScaledToGround",
       R"pb(constraints { name: "j" distance { a { body: "a" point: "p" } b { at { x: 1 y: -1 z: 0.5 } } length: 1.3 form: SCALED } })pb",
       1},
  };
}

// A random configuration (unit quaternions) and velocity of the two bodies.
struct State {
  VectorXd q, v;
};
State random_state(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  State s{VectorXd(14), VectorXd(12)};
  for (int b = 0; b < 2; ++b) {
    for (int k = 0; k < 3; ++k) s.q[7 * b + k] = u(rng);
    Eigen::Vector4d e(u(rng), u(rng), u(rng), u(rng));
    s.q.segment<4>(7 * b + 3) = e.normalized();
    for (int k = 0; k < 6; ++k) s.v[6 * b + k] = 2.0 * u(rng);
  }
  return s;
}

class SpatialJoints : public ::testing::TestWithParam<JointCase> {};

TEST_P(SpatialJoints, SizesAsWritten) {
  // Reference: the scene text (7 coordinates and 6 velocities per rigid body; the rows of proto/scene.proto).
  const Model model = model_from_text(std::string(kBodies) + GetParam().constraint);
  EXPECT_TRUE(model.spatial());
  EXPECT_EQ(model.nq(), 14);
  EXPECT_EQ(model.n(), 12);
  EXPECT_EQ(model.m(), GetParam().rows);
  EXPECT_EQ(model.conservative(), !GetParam().rheonomic);
}

TEST_P(SpatialJoints, PhiTMatchesCentralDifferenceInTime) {
  // Reference: (Phi(q, t + d) - Phi(q, t - d)) / 2d; exactly 0 for a scleronomic joint.
  const Model model = model_from_text(std::string(kBodies) + GetParam().constraint);
  std::mt19937 rng(14);
  double largest = 0.0;
  for (int k = 0; k < 20; ++k) {
    const State s = random_state(rng);
    const double t = 0.1 * k;
    const VectorXd fd = (model.phi(s.q, s.v, t + kFdStep) - model.phi(s.q, s.v, t - kFdStep)) / (2 * kFdStep);
    EXPECT_LE(max_abs(model.phi_t(s.q, t) - fd), kFdRel * (1 + max_abs(fd)));
    largest = std::max(largest, max_abs(fd));
  }
  EXPECT_EQ(largest > 0.1, GetParam().rheonomic);
}

TEST_P(SpatialJoints, JacobianMatchesCentralDifferenceOnTheConfigurationSpace) {
  // Reference: column j of B = (Phi(q (+) d e_j) - Phi(q (+) -d e_j)) / 2d.
  const Model model = model_from_text(std::string(kBodies) + GetParam().constraint);
  std::mt19937 rng(11);
  for (int k = 0; k < 20; ++k) {
    const State s = random_state(rng);
    MatrixXd fd(model.m(), model.n());
    VectorXd plus, minus;
    for (int j = 0; j < model.n(); ++j) {
      model.integrate(s.q, kFdStep * VectorXd::Unit(model.n(), j), plus);
      model.integrate(s.q, -kFdStep * VectorXd::Unit(model.n(), j), minus);
      fd.col(j) = (model.phi(plus, s.v, 0.3) - model.phi(minus, s.v, 0.3)) / (2 * kFdStep);
    }
    const MatrixXd B = model.B(s.q, 0.3);
    EXPECT_LE(max_abs(B - fd), kFdRel * (1 + max_abs(fd))) << "B =\n" << B << "\nfd =\n" << fd;
    EXPECT_LE(max_abs(MatrixXd(model.B_sparse(s.q, 0.3)) - B), 0.0) << "sparse and dense B differ";
  }
}

TEST_P(SpatialJoints, GMatchesDerivativeAlongTheMotion) {
  // Reference: along q(s) = q (+) s v, t(s) = t + s (constant velocities: the free motion of the coordinates,
  // zero acceleration), Phi_dd = g, so g = d/ds [B(q(s), t(s)) v + dPhi/dt(q(s), t(s))] at s = 0.
  const Model model = model_from_text(std::string(kBodies) + GetParam().constraint);
  std::mt19937 rng(12);
  double largest = 0.0;
  for (int k = 0; k < 20; ++k) {
    const State s = random_state(rng);
    VectorXd plus, minus;
    model.integrate(s.q, kFdStep * s.v, plus);
    model.integrate(s.q, -kFdStep * s.v, minus);
    const double t = 0.05 * k;  // and t(s) = t + s: a driver's time terms
    const VectorXd fd = (model.B(plus, t + kFdStep) * s.v + model.phi_t(plus, t + kFdStep) - model.B(minus, t - kFdStep) * s.v -
                         model.phi_t(minus, t - kFdStep)) / (2 * kFdStep);
    const VectorXd g = model.g(s.q, s.v, t);
    largest = std::max(largest, max_abs(fd));
    EXPECT_LE(max_abs(g - fd), kFdRel * (1 + max_abs(fd))) << "g = " << g.transpose() << "\nfd = " << fd.transpose();
  }
  EXPECT_GE(largest, 0.1) << "g never left zero: the test would not see a wrong one";
}

INSTANTIATE_TEST_SUITE_P(AllJoints, SpatialJoints, ::testing::ValuesIn(joint_cases()),
                         [](const ::testing::TestParamInfo<JointCase>& p) { return p.param.name; });

// Forces: with v = 0 (no damping, no gyroscopic moment) the force is minus the gradient of the potential on
// the configuration space, Q_j = -(U(q (+) d e_j) - U(q (+) -d e_j)) / 2d.
class SpatialForces : public ::testing::TestWithParam<const char*> {};

TEST_P(SpatialForces, QIsMinusTheGradientOfThePotential) {
  const Model model = model_from_text(std::string(kBodies) + GetParam());
  std::mt19937 rng(15);
  for (int k = 0; k < 20; ++k) {
    const State s = random_state(rng);
    const VectorXd zero = VectorXd::Zero(model.n());
    VectorXd fd(model.n()), plus, minus;
    for (int j = 0; j < model.n(); ++j) {
      model.integrate(s.q, kFdStep * VectorXd::Unit(model.n(), j), plus);
      model.integrate(s.q, -kFdStep * VectorXd::Unit(model.n(), j), minus);
      fd[j] = -(model.potential_energy(plus, 0.0) - model.potential_energy(minus, 0.0)) / (2 * kFdStep);
    }
    const VectorXd Q = model.Q(s.q, zero, 0.0);
    EXPECT_LE(max_abs(Q - fd), kFdRel * (1 + max_abs(fd))) << "Q = " << Q.transpose() << "\nfd = " << fd.transpose();
    EXPECT_GE(max_abs(fd), 0.1) << "no force: the test would not see a wrong one";
  }
}

INSTANTIATE_TEST_SUITE_P(
    AllForces, SpatialForces,
    ::testing::Values(R"pb(forces { name: "g" gravity { g { x: 1 y: -2 z: -9.81 } } })pb",
                      R"pb(forces { name: "f" point_force { point { body: "a" point: "q" } force { x: 3 y: -1 z: 2 } } })pb",
                      R"pb(forces { name: "s" spring { a { body: "a" point: "p" } b { body: "b" point: "p" } stiffness: 40 rest_length: 0.3 } })pb",
                      R"pb(forces { name: "s" spring { a { at { x: 1 } } b { body: "b" point: "p" } stiffness: 25 rest_length: 0.1 } })pb",
                      R"pb(forces { name: "s" spring { a { at_t { x: "1 + sin(t)" z: "t" } } b { body: "b" point: "p" } stiffness: 25 rest_length: 0.1 } })pb",
                      R"pb(forces { name: "r" rotational_spring { body_a: "a" body_b: "b" axis_a { z: 1 } normal_a { x: 1 } normal_b { y: 1 } stiffness: 7 rest_angle: 0.4 } })pb",
                      R"pb(forces { name: "r" rotational_spring { body_b: "a" axis_a { x: 1 y: 1 } normal_a { z: 1 } normal_b { z: 1 x: 0.3 } stiffness: 3 } })pb"));

// The body-frame angular velocity of body `b` from the quaternion's rate: w_b = 2 Im(e^* de/dt), de/dt by a
// central difference along q (+) s v (independent of the principal frame the velocities are about).
Vector3d body_rate_from_quaternion(const Model& model, const VectorXd& q, const VectorXd& v, int b) {
  VectorXd plus, minus;
  model.integrate(q, kFdStep * v, plus);
  model.integrate(q, -kFdStep * v, minus);
  const Eigen::Vector4d ed = (plus.segment<4>(7 * b + 3) - minus.segment<4>(7 * b + 3)) / (2 * kFdStep);
  const Eigen::Quaterniond e(q[7 * b + 3], q[7 * b + 4], q[7 * b + 5], q[7 * b + 6]);
  return 2.0 * (e.conjugate() * Eigen::Quaterniond(ed[0], ed[1], ed[2], ed[3])).vec();
}

TEST(SpatialForces, DampersDissipateAndMomentsDoTheirWork) {
  // A rotational damper takes out the power c (dtheta/dt)^2, with dtheta/dt from the potential U = r^2/2 of a
  // unit spring on the same angle: (dU/ds)^2 = r^2 (dr/ds)^2 = 2 U (dtheta/dt)^2. A constant moment's power is
  // tau . w: tau_b . w_b in the body frame, tau . (R w_b) in the world frame (R from the quaternion).
  const std::string angle = R"pb(body_a: "a" body_b: "b" axis_a { z: 1 } normal_a { x: 1 } normal_b { y: 1 })pb";
  const Model plain = model_from_text(std::string(kBodies));
  const Model damped = model_from_text(std::string(kBodies) + "forces { name: \"r\" rotational_spring { " + angle + " damping: 2 } }");
  const Model unit = model_from_text(std::string(kBodies) + "forces { name: \"r\" rotational_spring { " + angle + " stiffness: 1 } }");
  const Model body_moment =
      model_from_text(std::string(kBodies) + R"pb(forces { name: "m" torque { body: "a" moment { x: 1 y: -2 z: 0.5 } body_frame: true } })pb");
  const Model world_moment = model_from_text(std::string(kBodies) + R"pb(forces { name: "m" torque { body: "b" moment { x: -1 z: 3 } } })pb");
  EXPECT_FALSE(damped.conservative());
  EXPECT_FALSE(body_moment.conservative());
  std::mt19937 rng(16);
  for (int k = 0; k < 20; ++k) {
    const State s = random_state(rng);
    const VectorXd gyroscopic = plain.Q(s.q, s.v, 0.0);
    VectorXd plus, minus;
    unit.integrate(s.q, kFdStep * s.v, plus);
    unit.integrate(s.q, -kFdStep * s.v, minus);
    const double dU = (unit.potential_energy(plus, 0.0) - unit.potential_energy(minus, 0.0)) / (2 * kFdStep);
    const double rate2 = dU * dU / (2 * unit.potential_energy(s.q, 0.0));
    EXPECT_NEAR((damped.Q(s.q, s.v, 0.0) - gyroscopic).dot(s.v), -2.0 * rate2, kFdRel * (1 + rate2));
    const Vector3d wa = body_rate_from_quaternion(plain, s.q, s.v, 0), wb = body_rate_from_quaternion(plain, s.q, s.v, 1);
    EXPECT_NEAR((body_moment.Q(s.q, s.v, 0.0) - gyroscopic).dot(s.v), Vector3d(1, -2, 0.5).dot(wa), kFdRel * 10);
    const Matrix3d Rb = Eigen::Quaterniond(s.q[10], s.q[11], s.q[12], s.q[13]).toRotationMatrix();
    EXPECT_NEAR((world_moment.Q(s.q, s.v, 0.0) - gyroscopic).dot(s.v), Vector3d(-1, 0, 3).dot(Rb * wb), kFdRel * 10);
  }
}

// The textbook rotation matrix of a unit quaternion (w, x, y, z), written out: world <- body.
Matrix3d rotation_of(double w, double x, double y, double z) {
  Matrix3d R;
  R << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),  //
      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),    //
      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
  return R;
}

const char* const kFreeBody = R"pb(
bodies {
  name: "a"
  rigid {
    mass: 2
    inertia { xx: 0.3 yy: 0.2 zz: 0.25 xy: 0.02 xz: -0.01 yz: 0.03 }
    position { x: 0.1 y: -0.2 z: 0.3 }
    orientation { w: 0.9 x: 0.1 y: -0.3 z: 0.2 }
    velocity { x: 1 y: 2 z: -0.5 }
    angular_velocity { x: 3 y: -1 z: 2 }
  }
  points { name: "p" local { x: 0.3 y: -0.1 z: 0.2 } }
}
)pb";

TEST(SpatialBody, InitialStateAndPointsAreInTheBodyFrameAsGiven) {
  // Reference: the scene's quaternion normalized, the rotation matrix written out, the full inertia tensor:
  // p = x + R l, 1/2 m |v|^2 + 1/2 w_b . J w_b, whatever the principal frame the model turns the velocities to.
  const Model model = model_from_text(kFreeBody);
  const double norm = std::sqrt(0.81 + 0.01 + 0.09 + 0.04);
  const Matrix3d R = rotation_of(0.9 / norm, 0.1 / norm, -0.3 / norm, 0.2 / norm);
  const Vector3d x(0.1, -0.2, 0.3), l(0.3, -0.1, 0.2), v(1, 2, -0.5), w(3, -1, 2);
  Matrix3d J;
  J << 0.3, 0.02, -0.01, 0.02, 0.2, 0.03, -0.01, 0.03, 0.25;
  desc::PointRef p;
  p.body = "a";
  p.point = "p";
  EXPECT_LE((model.point_position3(p, model.initial_q(), 0.0) - (x + R * l)).norm(), 1e-15);
  EXPECT_NEAR(model.initial_q().segment<4>(3).norm(), 1.0, 1e-15);
  EXPECT_NEAR(model.kinetic_energy(model.initial_v()), 0.5 * 2 * v.squaredNorm() + 0.5 * w.dot(J * w), 1e-13);
  EXPECT_EQ(model.coordinate_names(), (std::vector<std::string>{"a.x", "a.y", "a.z", "a.e0", "a.e1", "a.e2", "a.e3"}));
  EXPECT_EQ(model.velocity_names(), (std::vector<std::string>{"a.vx", "a.vy", "a.vz", "a.w1", "a.w2", "a.w3"}));
}

TEST(SpatialBody, AccelerationIsEulersEquationsWithTheFullTensor) {
  // Reference: a free body's angular acceleration in the body frame, J wd_b = -w_b x (J w_b) (Euler's
  // equations with the tensor as given); the model's is about the principal axes, M^-1 Q: turned back to
  // the body frame through the point velocities, R (wd x l) must agree for every body point l.
  const Model model = model_from_text(kFreeBody);
  Matrix3d J;
  J << 0.3, 0.02, -0.01, 0.02, 0.2, 0.03, -0.01, 0.03, 0.25;
  const Vector3d w(3, -1, 2);
  const Vector3d wd_body = J.inverse() * (-w.cross(J * w));
  const VectorXd a = model.inv_mass().cwiseProduct(model.Q(model.initial_q(), model.initial_v(), 0.0));
  EXPECT_LE(a.head<3>().norm(), 1e-15) << "no force on the centre of mass";
  // The model's wd is about its principal axes; seen through a body point, J_p a = R (wd x l) in the world
  // frame (its centre of mass does not accelerate), with J_p a = d/ds p(q (+) s a) at s = 0.
  desc::PointRef p;
  p.body = "a";
  p.point = "p";
  const Eigen::Quaterniond e(model.initial_q()[3], model.initial_q()[4], model.initial_q()[5], model.initial_q()[6]);
  const Vector3d expected = e.toRotationMatrix() * wd_body.cross(Vector3d(0.3, -0.1, 0.2));
  VectorXd plus, minus;
  model.integrate(model.initial_q(), kFdStep * a, plus);
  model.integrate(model.initial_q(), -kFdStep * a, minus);
  const Vector3d fd = (model.point_position3(p, plus, 0.0) - model.point_position3(p, minus, 0.0)) / (2 * kFdStep);
  EXPECT_LE((fd - expected).norm(), kFdRel * (1 + expected.norm())) << "fd " << fd.transpose() << " expected "
                                                                  << expected.transpose();
}

TEST(SpatialBody, ConfigurationSpaceOperationsAgree) {
  // Reference: difference inverts integrate; coordinate_rate is the derivative of q (+) s v at s = 0
  // (central difference); the quaternion stays unit to rounding over 1e5 increments.
  const Model model = model_from_text(std::string(kBodies));
  std::mt19937 rng(13);
  for (int k = 0; k < 20; ++k) {
    const State s = random_state(rng);
    VectorXd moved;
    const VectorXd d = 0.3 * s.v;
    model.integrate(s.q, d, moved);
    EXPECT_LE(max_abs(model.difference(moved, s.q) - d), 1e-12);
    VectorXd plus, minus;
    model.integrate(s.q, kFdStep * s.v, plus);
    model.integrate(s.q, -kFdStep * s.v, minus);
    const VectorXd fd = (plus - minus) / (2 * kFdStep);
    EXPECT_LE(max_abs(model.coordinate_rate(s.q, s.v) - fd), kFdRel * (1 + max_abs(fd)));
  }
  State s = random_state(rng);
  for (int k = 0; k < 100000; ++k) model.integrate(s.q, 1e-3 * s.v, s.q);
  EXPECT_NEAR(s.q.segment<4>(3).norm(), 1.0, 1e-15);
  EXPECT_NEAR(s.q.segment<4>(10).norm(), 1.0, 1e-15);
}

TEST(SpatialBody, PlanarScenesKeepTheirCoordinates) {
  // Reference: a planar scene's configuration space is R^n: q (+) d = q + d exactly, nq = n.
  const Model model = model_from_text(R"pb(bodies { name: "p" planar { mass: 1 inertia: 0.1 } })pb");
  EXPECT_FALSE(model.spatial());
  EXPECT_EQ(model.nq(), model.n());
  const VectorXd q = (VectorXd(3) << 0.1, -0.2, 0.3).finished(), d = (VectorXd(3) << 1e-17, 2.0, -0.3).finished();
  VectorXd out;
  model.integrate(q, d, out);
  EXPECT_EQ(out, VectorXd(q + d));
  EXPECT_EQ(model.difference(out, q), VectorXd(out - q));
}

struct BadScene {
  const char* name;
  std::string text;
  const char* where;  // the field path the error must name
  const char* says;   // and a phrase of its message
};

TEST(SpatialScene, BadScenesNameTheField) {
  const std::string two = std::string(kBodies);
  const std::vector<BadScene> cases = {
      {"mixed kinds", R"pb(bodies { name: "r" rigid { mass: 1 inertia { xx: 1 yy: 1 zz: 1 } } } bodies { name: "p" planar { mass: 1 inertia: 1 } })pb",
       "bodies[1]", "planar"},
      {"not positive definite", R"pb(bodies { name: "r" rigid { mass: 1 inertia { xx: 1 yy: 1 zz: 0 } } })pb",
       "bodies[0].rigid.inertia", "positive definite"},
      {"not a body's inertia", R"pb(bodies { name: "r" rigid { mass: 1 inertia { xx: 1 yy: 1 zz: 3 } } })pb",
       "bodies[0].rigid.inertia", "sum of the other two"},
      {"zero quaternion", R"pb(bodies { name: "r" rigid { mass: 1 inertia { xx: 1 yy: 1 zz: 1 } orientation {} } })pb",
       "bodies[0].rigid.orientation", "not all zero"},
      {"two orientations",
       R"pb(bodies { name: "r" rigid { mass: 1 inertia { xx: 1 yy: 1 zz: 1 } orientation { w: 1 } axis_angle { axis { z: 1 } angle: 1 } } })pb",
       "bodies[0].rigid.axis_angle", "not both"},
      {"initial_position on a rigid body",
       R"pb(bodies { name: "r" rigid { mass: 1 inertia { xx: 1 yy: 1 zz: 1 } } initial_position: [1, 2, 3, 1, 0, 0, 0] })pb",
       "bodies[0].initial_position", "rigid.position"},
      {"planar joint in a spatial scene", two + R"pb(constraints { name: "k" angle_lock { body_a: "a" body_b: "b" } })pb",
       "constraints[0]", "planar kind"},
      {"revolute without its axes", two + R"pb(constraints { name: "k" revolute { a { body: "a" point: "p" } b { body: "b" point: "p" } } })pb",
       "constraints[0].revolute.axis_a", "axis"},
      {"spherical in a planar scene",
       R"pb(bodies { name: "p" planar { mass: 1 inertia: 1 } } constraints { name: "k" spherical { a { body: "p" } b { at {} } } })pb",
       "constraints[0].spherical", "rigid"},
      {"z in a planar scene",
       R"pb(bodies { name: "p" planar { mass: 1 inertia: 1 } points { name: "c" local { z: 1 } } })pb",
       "bodies[0].points[0].local.z", "spatial"},
      {"same body", two + R"pb(constraints { name: "k" spherical { a { body: "a" point: "p" } b { body: "a" point: "q" } } })pb",
       "constraints[0].spherical.b", "same body"},
      {"a fixed and a moving ground point",
       two + R"pb(constraints { name: "k" spherical { a { body: "a" } b { at {} at_t { x: "t" } } } })pb",
       "constraints[0].spherical.b.at_t", "not both"},
      {"a moving point on a body", two + R"pb(constraints { name: "k" spherical { a { body: "a" at_t { x: "t" } } b {} } })pb",
       "constraints[0].spherical.a.at_t", "ground points"},
      {"a bad path", two + R"pb(constraints { name: "k" spherical { a { body: "a" } b { at_t { z: "t +" } } } })pb",
       "constraints[0].spherical.b.at_t.z", "column"},
      {"z(t) in a planar scene",
       R"pb(bodies { name: "p" planar { mass: 1 inertia: 1 } } constraints { name: "k" revolute { a { body: "p" } b { at_t { x: "t" z: "t" } } } })pb",
       "constraints[0].revolute.b.at_t.z", "planar"},
      {"planar force", two + R"pb(forces { name: "f" torsional_spring { body_a: "a" body_b: "b" stiffness: 1 } })pb", "forces[0]",
       "planar kind"},
      {"a scalar torque", two + R"pb(forces { name: "f" torque { body: "a" torque: 1 } })pb", "forces[0].torque.torque", "moment"},
      {"normal along the axis",
       two + R"pb(constraints { name: "k" prismatic { a { body: "a" } b { body: "b" } axis_a { x: 1 } axis_b { x: 1 } normal_a { x: 2 } normal_b { y: 1 } } })pb",
       "constraints[0].prismatic.normal_a", "parallel to the axis"},
      {"prismatic in a planar scene",
       R"pb(bodies { name: "p" planar { mass: 1 inertia: 1 } } constraints { name: "k" prismatic { a { body: "p" } b { at {} } } })pb",
       "constraints[0].prismatic", "rigid"},
      {"bad drive", two + R"pb(constraints { name: "k" driven_rotation { body_b: "a" axis_a { z: 1 } normal_a { x: 1 } normal_b { x: 1 } expression: "sni(t)" } })pb",
       "constraints[0].driven_rotation.expression", "unknown function"},
  };
  for (const BadScene& c : cases) {
    try {
      (void)model_from_text(c.text);
      ADD_FAILURE() << c.name << ": no error";
    } catch (const SceneError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(c.where), std::string::npos) << c.name << ": " << what;
      EXPECT_NE(what.find(c.says), std::string::npos) << c.name << ": " << what;
    }
  }
}

}  // namespace
}  // namespace stagger::scene_model

namespace stagger::scene_model {
namespace {

// `assemble` on a spatial closed loop: scenes/spatial_slider_crank.pbtxt with its crank kept (position,
// orientation and their rates) and the rod and slider guessed (3 cm and 0.1 rad off, at rest). Reference: the
// shipped scene's state, consistent to rounding (its B v = 0 and Phi = 0 solved by hand, the scene's comment).
TEST(SpatialAssemble, ClosesTheSliderCrankFromItsCrank) {
  const SceneDescription shipped = load_scene_file(test::source_path("scenes/spatial_slider_crank.pbtxt")).description();
  SceneDescription guessed = shipped;
  for (desc::Body& b : guessed.bodies) {
    auto& r = std::get<desc::RigidBody>(b.kind);
    if (b.name == "crank") continue;
    r.position.x += 0.03;
    r.position.z -= 0.02;
    r.axis_angle = desc::AxisAngle{desc::Vec2{0.3, 1.0, -0.5}, 0.1};
    r.velocity = desc::Vec2{};
    r.angular_velocity = desc::Vec2{};
  }
  guessed.assemble = desc::Assemble{{"crank.x", "crank.y", "crank.z", "crank.e0"}};
  const Model reference(shipped), assembled(guessed);
  EXPECT_LE(max_abs(assembled.difference(assembled.initial_q(), reference.initial_q())), 1e-10)
      << assembled.initial_q().transpose() << "\n" << reference.initial_q().transpose();
  EXPECT_LE(max_abs(assembled.initial_v() - reference.initial_v()), 1e-9);
  // assemble's own bound: max |Phi| <= 1e-13 (1 + max |q|) (docs/method.md 2.1).
  EXPECT_LE(max_abs(assembled.phi(assembled.initial_q(), assembled.initial_v(), 0.0)),
            1e-13 * (1 + assembled.initial_q().cwiseAbs().maxCoeff()));
  EXPECT_NEAR(assembled.initial_q().segment<4>(10).norm(), 1.0, 1e-15);
}

}  // namespace
}  // namespace stagger::scene_model
