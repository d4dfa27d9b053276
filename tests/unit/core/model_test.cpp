// Unit tests of the shared model (core/src/model.cpp, constraints.cpp, forces.cpp,
// layout.cpp). References: closed forms written out here from the scene texts and proto/scene.proto,
// and independent central finite differences of Phi, phi_t, B and the potential energy.
//
// Finite-difference error model (used for every FD tolerance below): a central difference with
// step d = 1e-6 has truncation error d^2/6 |f'''| ~ 2e-13 |f'''| and rounding error
// ~ 2^-53 |f| / d ~ 1.1e-10 |f|. With |f|, |f'''| = O(1..10) in these scenes the expected error is
// ~1e-9 of the scale; the tolerances are 1e-8 (1 + scale), i.e. about 10x that.
#include <cmath>
#include <functional>
#include <ostream>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/model.hpp"
#include "test_support.hpp"

namespace stagger::scene_model {
namespace {

using Eigen::MatrixXd;
using Eigen::Vector2d;
using Eigen::VectorXd;

constexpr double kFdStep = 1e-6;   // central-difference step (see the error model above)
constexpr double kFdRel = 1e-8;    // FD tolerance: kFdRel * (1 + scale)
constexpr double kExactRel = 1e-12;  // closed form vs model: the same arithmetic up to rounding

Model model_from_text(const std::string& text) {
  const LoadedScene loaded = parse_scene(text, "inline.pbtxt");
  return Model(loaded.description());
}

VectorXd random_vector(std::mt19937& rng, int size, double scale) {
  std::uniform_real_distribution<double> dist(-scale, scale);
  VectorXd out(size);
  for (int i = 0; i < size; ++i) out[i] = dist(rng);
  return out;
}

double max_abs(const MatrixXd& x) { return x.size() == 0 ? 0.0 : x.cwiseAbs().maxCoeff(); }

// Body-frame vector (lx, ly) rotated by th (the layout's convention, proto/scene.proto).
Vector2d rot(double th, double lx, double ly) {
  return {std::cos(th) * lx - std::sin(th) * ly, std::sin(th) * lx + std::cos(th) * ly};
}

// Unit normal of a line with direction (dx, dy): the direction turned +90 deg, normalised.
Vector2d line_normal(double dx, double dy) { return Vector2d(-dy, dx) / std::hypot(dx, dy); }

// ---------------------------------------------------------------------------------------------
// T1 (METHOD.md section 4): the crank's B against central differences of Phi, and Eq. (34).

TEST(SliderCrank, JacobianMatchesCentralDifferenceT1) {
  // scenes/slider_crank.pbtxt: q = (theta, phi, x, y), r = 0.1, l1 = 0.2, l - l1 = 0.2.
  const LoadedScene loaded = load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const Model model(loaded.description());
  ASSERT_EQ(model.n(), 4);
  ASSERT_EQ(model.m(), 3);
  std::mt19937 rng(1988);  // fixed seed: Park and Chiou's year
  const VectorXd v0 = VectorXd::Zero(4);
  double worst = 0.0;
  for (int sample = 0; sample < 100; ++sample) {
    const VectorXd q = random_vector(rng, 4, M_PI);
    MatrixXd fd(3, 4);
    for (int j = 0; j < 4; ++j) {
      const VectorXd dq = kFdStep * VectorXd::Unit(4, j);
      fd.col(j) = (model.phi(q + dq, v0, 0.0) - model.phi(q - dq, v0, 0.0)) / (2 * kFdStep);
    }
    const MatrixXd B = model.B(q, 0.0);
    worst = std::max(worst, max_abs(B - fd));
    ASSERT_LE(max_abs(B - fd), 1e-7) << "q = " << q.transpose() << "\nB =\n" << B << "\nfd =\n" << fd;
  }
  // Pass condition of T1 is 1e-7; METHOD.md measured 3.0e-10 (the FD error model above).
  EXPECT_LE(worst, 1e-7) << "max |B - fd| over 100 random q";
}

TEST(SliderCrank, JacobianEntryIsMinusL1SinPhiNotThePapersTypo) {
  // METHOD.md section 2 item 1: dPhi_1/dphi = -l1 sin(phi) (l1 = 0.2), the paper prints -l1 sin(theta).
  const LoadedScene loaded = load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const Model model(loaded.description());
  const double l1 = 0.2;
  std::mt19937 rng(34);  // fixed seed (Eq. 34)
  double largest_typo_gap = 0.0;
  for (int sample = 0; sample < 100; ++sample) {
    const VectorXd q = random_vector(rng, 4, M_PI);
    const double entry = model.B(q, 0.0)(0, 1);
    // sin evaluated the same way in the model: equal up to one rounding.
    EXPECT_NEAR(entry, -l1 * std::sin(q[1]), 1e-15) << "q = " << q.transpose();
    largest_typo_gap = std::max(largest_typo_gap, std::abs(entry - (-l1 * std::sin(q[0]))));
  }
  // |sin(phi) - sin(theta)| reaches up to 2 over random angles; METHOD.md T1 saw the typo off by
  // up to 0.40 along the real motion. Over 100 random q the gap must be far above rounding.
  EXPECT_GE(largest_typo_gap, 0.1) << "B(0, phi) is indistinguishable from the typo -l1 sin(theta)";
  // At the scene's initial state (theta = pi/2, phi = -0.2527): -l1 sin(phi) = 0.0500, typo -0.2000.
  const VectorXd q0 = model.initial_q();
  const double entry0 = model.B(q0, 0.0)(0, 1);
  EXPECT_NEAR(entry0, 0.05, 1e-12) << "initial q = " << q0.transpose();
  EXPECT_GE(std::abs(entry0 - (-l1 * std::sin(q0[0]))), 0.2) << "entry " << entry0;
}

TEST(SliderCrank, JacobianMatchesCorrectedEquation34) {
  // Eq. (34) with the corrected entry (METHOD.md section 2 item 1), from Phi of the scene header:
  // rows (r cos th - x + l1 cos phi, r sin th - y + l1 sin phi, (l - l1) sin phi + y).
  const LoadedScene loaded = load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const Model model(loaded.description());
  const double r = 0.1, l1 = 0.2, l_l1 = 0.2;
  std::mt19937 rng(33);
  for (int sample = 0; sample < 20; ++sample) {
    const VectorXd q = random_vector(rng, 4, M_PI);
    const double th = q[0], ph = q[1];
    MatrixXd ref(3, 4);
    ref << -r * std::sin(th), -l1 * std::sin(ph), -1, 0,  //
        r * std::cos(th), l1 * std::cos(ph), 0, -1,       //
        0, l_l1 * std::cos(ph), 0, 1;
    const MatrixXd B = model.B(q, 0.0);
    EXPECT_LE(max_abs(B - ref), 1e-15) << "q = " << q.transpose() << "\nB =\n" << B << "\nref =\n" << ref;
    VectorXd phi_ref(3);
    phi_ref << r * std::cos(th) - q[2] + l1 * std::cos(ph), r * std::sin(th) - q[3] + l1 * std::sin(ph),
        l_l1 * std::sin(ph) + q[3];
    const VectorXd phi = model.phi(q, VectorXd::Zero(4), 0.0);
    EXPECT_LE(max_abs(phi - phi_ref), 1e-15) << "phi = " << phi.transpose() << "\nref = " << phi_ref.transpose();
  }
}

// ---------------------------------------------------------------------------------------------
// Every constraint kind, on every body kind: Phi against a closed form written out here, and B,
// phi_t and g against central differences of the model's own Phi.

using PhiFn = std::function<VectorXd(const VectorXd& q, const VectorXd& v, double t)>;

struct KindCase {
  std::string name;
  std::string text;
  int n;
  std::vector<bool> nonholonomic;  // per row
  bool rheonomic;                  // phi_t is not identically zero
  PhiFn phi_ref;
};

void PrintTo(const KindCase& c, std::ostream* os) { *os << c.name; }

std::vector<KindCase> kind_cases() {
  std::vector<KindCase> cases;

  // Particles: a SQUARED distance to a ground point (through a named point at local 0), a SCALED
  // distance between two particles, and a particle-particle pin. q = (px, py, sx, sy).
  cases.push_back({"ParticleDistancesAndPin",
                   R"pb(
bodies { name: "p" particle { mass: 1.5 } points { name: "c" local { x: 0 y: 0 } } }
bodies { name: "s" particle { mass: 0.5 } }
constraints { name: "rod_sq" distance { a { body: "p" point: "c" } b { body: "ground" at { x: 0.3 y: -0.2 } } length: 1.2 form: SQUARED } }
constraints { name: "rod_sc" distance { a { body: "p" } b { body: "s" } length: 0.7 form: SCALED } }
constraints { name: "pin_pp" revolute { a { body: "s" } b { body: "p" } } }
)pb",
                   4,
                   {false, false, false, false},
                   false,
                   [](const VectorXd& q, const VectorXd&, double) {
                     VectorXd out(4);
                     const Vector2d p(q[0], q[1]), s(q[2], q[3]);
                     out[0] = (p - Vector2d(0.3, -0.2)).squaredNorm() - 1.2 * 1.2;
                     out[1] = ((p - s).squaredNorm() - 0.7 * 0.7) / (2 * 0.7);
                     out.segment<2>(2) = s - p;
                     return out;
                   }});

  // A balanced rotor (no mass) pinned to a planar body in (x, y, angle) order, that body pinned to
  // the ground, and a SCALED distance between points of the two. q = (th, x, y, psi).
  cases.push_back({"RotorPlanarRevolute",
                   R"pb(
bodies { name: "crank" rotor { inertia: 0.02 pivot { x: 0.1 y: -0.2 } } points { name: "tip" local { x: 0.3 y: 0.1 } } }
bodies { name: "link" planar { mass: 2.0 inertia: 0.05 } points { name: "end" local { x: -0.25 y: 0.05 } } points { name: "far" local { x: 0.3 y: -0.1 } } }
constraints { name: "pin" revolute { a { body: "crank" point: "tip" } b { body: "link" point: "end" } } }
constraints { name: "anchor" revolute { a { body: "link" point: "far" } b { at { x: 0.5 y: 0.4 } } } }
constraints { name: "tie" distance { a { body: "crank" point: "tip" } b { body: "link" point: "far" } length: 0.6 form: SCALED } }
)pb",
                   4,
                   {false, false, false, false, false},
                   false,
                   [](const VectorXd& q, const VectorXd&, double) {
                     VectorXd out(5);
                     const Vector2d tip = Vector2d(0.1, -0.2) + rot(q[0], 0.3, 0.1);
                     const Vector2d c(q[1], q[2]);
                     const Vector2d end = c + rot(q[3], -0.25, 0.05);
                     const Vector2d far = c + rot(q[3], 0.3, -0.1);
                     out.segment<2>(0) = tip - end;
                     out.segment<2>(2) = far - Vector2d(0.5, 0.4);
                     out[4] = ((tip - far).squaredNorm() - 0.36) / 1.2;
                     return out;
                   }});

  // Point-on-line with non-axis directions on a planar body (angle first), a planar body's origin
  // (x, y, angle order) and a massive rotor's point; angle locks body-body and to the ground on
  // either side. q = (a.th, a.x, a.y, b.x, b.y, b.th, r.th).
  cases.push_back({"PlanarAngleFirstLinesAndLocks",
                   R"pb(
bodies { name: "a" planar { mass: 1.0 inertia: 0.1 angle_first: true } points { name: "slider" local { x: 0.2 y: 0.05 } } }
bodies { name: "b" planar { mass: 3.0 inertia: 0.2 angle_first: false } }
bodies { name: "r" rotor { inertia: 0.03 pivot { x: -0.1 y: 0.2 } mass: 0.5 com { x: 0.1 y: 0.02 } } points { name: "p" local { x: 0.4 y: -0.1 } } }
constraints { name: "slot_a" point_on_line { point { body: "a" point: "slider" } line_point { x: 0.2 y: -0.1 } direction { x: 1 y: 2 } } }
constraints { name: "slot_b" point_on_line { point { body: "b" } line_point { x: -0.3 y: 0.0 } direction { x: -0.6 y: 0.8 } } }
constraints { name: "slot_r" point_on_line { point { body: "r" point: "p" } line_point { x: 0 y: 0.5 } direction { x: 3 y: -1 } } }
constraints { name: "lock_ab" angle_lock { body_a: "a" body_b: "b" angle: 0.3 } }
constraints { name: "lock_gr" angle_lock { body_a: "ground" body_b: "r" angle: -0.2 } }
constraints { name: "lock_bg" angle_lock { body_a: "b" angle: 0.1 } }
)pb",
                   7,
                   {false, false, false, false, false, false},
                   false,
                   [](const VectorXd& q, const VectorXd&, double) {
                     VectorXd out(6);
                     const Vector2d slider = Vector2d(q[1], q[2]) + rot(q[0], 0.2, 0.05);
                     out[0] = line_normal(1, 2).dot(slider - Vector2d(0.2, -0.1));
                     out[1] = line_normal(-0.6, 0.8).dot(Vector2d(q[3], q[4]) - Vector2d(-0.3, 0.0));
                     const Vector2d rp = Vector2d(-0.1, 0.2) + rot(q[6], 0.4, -0.1);
                     out[2] = line_normal(3, -1).dot(rp - Vector2d(0.0, 0.5));
                     out[3] = q[5] - q[0] - 0.3;
                     out[4] = q[6] - 0.0 + 0.2;
                     out[5] = 0.0 - q[5] - 0.1;
                     return out;
                   }});

  // Driven (rheonomic) angles: poly + sinusoid between a rotor and a planar body (angle first), a
  // pure sinusoid from the ground to the rotor; a pin of the planar body's origin to the ground.
  // q = (r.th, b.th, b.x, b.y).
  cases.push_back({"DrivenAngles",
                   R"pb(
bodies { name: "r" rotor { inertia: 0.03 } }
bodies { name: "b" planar { mass: 1.0 inertia: 0.1 angle_first: true } }
constraints { name: "drive_rb" driven_angle { body_a: "r" body_b: "b" poly: [0.1, 0.5, -0.3, 0.2] amplitude: 0.4 omega: 3.0 phase: 0.2 } }
constraints { name: "drive_gr" driven_angle { body_b: "r" amplitude: 0.7 omega: 2.0 } }
constraints { name: "pin_b" revolute { a { body: "b" } b { at { x: 0.1 y: 0.2 } } } }
)pb",
                   4,
                   {false, false, false, false},
                   true,
                   [](const VectorXd& q, const VectorXd&, double t) {
                     VectorXd out(4);
                     const double f1 = 0.1 + 0.5 * t - 0.3 * t * t + 0.2 * t * t * t + 0.4 * std::sin(3.0 * t + 0.2);
                     const double f2 = 0.7 * std::sin(2.0 * t);
                     out[0] = q[1] - q[0] - f1;
                     out[1] = q[0] - f2;
                     out[2] = q[2] - 0.1;
                     out[3] = q[3] - 0.2;
                     return out;
                   }});

  // Knife edges (nonholonomic) on planar bodies in both coordinate orders, and a holonomic SCALED
  // distance between them. q = (s.x, s.y, s.th, c.th, c.x, c.y).
  cases.push_back({"KnifeEdges",
                   R"pb(
bodies { name: "sleigh" planar { mass: 1.0 inertia: 0.1 } }
bodies { name: "cart" planar { mass: 2.0 inertia: 0.3 angle_first: true } points { name: "hitch" local { x: -0.4 y: 0 } } }
constraints { name: "edge_s" knife_edge { body: "sleigh" } }
constraints { name: "edge_c" knife_edge { body: "cart" } }
constraints { name: "tow" distance { a { body: "sleigh" } b { body: "cart" point: "hitch" } length: 0.8 form: SCALED } }
)pb",
                   6,
                   {true, true, false},
                   false,
                   [](const VectorXd& q, const VectorXd& v, double) {
                     VectorXd out(3);
                     out[0] = -std::sin(q[2]) * v[0] + std::cos(q[2]) * v[1];
                     out[1] = -std::sin(q[3]) * v[4] + std::cos(q[3]) * v[5];
                     const Vector2d hitch = Vector2d(q[4], q[5]) + rot(q[3], -0.4, 0.0);
                     out[2] = ((Vector2d(q[0], q[1]) - hitch).squaredNorm() - 0.64) / 1.6;
                     return out;
                   }});

  // Drivers written as expressions (issue 13): the issue's asin(r sin wt) plus a polynomial, rotor to planar
  // body; a product, atan2, exp and a constant power from the ground to the rotor. q = (r.th, b.th, b.x, b.y).
  cases.push_back({"ExpressionDrivenAngles",
                   R"pb(
bodies { name: "r" rotor { inertia: 0.03 } }
bodies { name: "b" planar { mass: 1.0 inertia: 0.1 angle_first: true } }
constraints { name: "drive_rb" driven_angle { body_a: "r" body_b: "b" expression: "asin(0.1*sin(10*t)) + 0.2*t^2 - t/3" } }
constraints { name: "drive_gr" driven_angle { body_b: "r" expression: "atan2(sin(t), 2 + cos(t)) * exp(-0.5*t) + sqrt(1+t)^1.5" } }
constraints { name: "pin_b" revolute { a { body: "b" } b { at { x: 0.1 y: 0.2 } } } }
)pb",
                   4,
                   {false, false, false, false},
                   true,
                   [](const VectorXd& q, const VectorXd&, double t) {
                     VectorXd out(4);
                     const double f1 = std::asin(0.1 * std::sin(10 * t)) + 0.2 * t * t - t / 3;
                     const double f2 = std::atan2(std::sin(t), 2 + std::cos(t)) * std::exp(-0.5 * t) + std::pow(1 + t, 0.75);
                     out[0] = q[1] - q[0] - f1;
                     out[1] = q[0] - f2;
                     out[2] = q[2] - 0.1;
                     out[3] = q[3] - 0.2;
                     return out;
                   }});

  // Ground points on prescribed paths (PointRef.at_t): a planar body's point pinned to one, SCALED and
  // SQUARED distances from a rotor's point and a particle to others (an unset y is 0), and a moving ground
  // point on a line fixed in the planar body. q = (b.x, b.y, b.th, r.th, p.x, p.y).
  cases.push_back({"MovingGroundPoints",
                   R"pb(
bodies { name: "b" planar { mass: 2.0 inertia: 0.05 } points { name: "tip" local { x: 0.3 y: -0.1 } } }
bodies { name: "r" rotor { inertia: 0.02 pivot { x: 0.1 y: -0.2 } } points { name: "rim" local { x: 0.25 y: 0.05 } } }
bodies { name: "p" particle { mass: 0.5 } }
constraints { name: "pin" revolute { a { body: "b" point: "tip" } b { at_t { x: "0.2*sin(3*t)" y: "0.1*t^2 - cos(2*t)" } } } }
constraints { name: "rod_r" distance { a { at_t { x: "0.5 + 0.1*cos(4*t)" y: "tanh(t)" } } b { body: "r" point: "rim" } length: 0.7 form: SCALED } }
constraints { name: "rod_p" distance { a { body: "p" } b { body: "ground" at_t { x: "cosh(0.5*t)" } } length: 1.1 } }
constraints { name: "track" point_on_line { point { at_t { x: "0.3*t" y: "sinh(0.4*t)" } } line_body: "b" line_point { x: 0.1 y: 0.2 } direction { x: 1 y: 2 } } }
)pb",
                   6,
                   {false, false, false, false, false},
                   true,
                   [](const VectorXd& q, const VectorXd&, double t) {
                     VectorXd out(5);
                     const Vector2d c(q[0], q[1]);
                     const Vector2d tip = c + rot(q[2], 0.3, -0.1);
                     out.segment<2>(0) = tip - Vector2d(0.2 * std::sin(3 * t), 0.1 * t * t - std::cos(2 * t));
                     const Vector2d rim = Vector2d(0.1, -0.2) + rot(q[3], 0.25, 0.05);
                     const Vector2d p2(0.5 + 0.1 * std::cos(4 * t), std::tanh(t));
                     out[2] = ((p2 - rim).squaredNorm() - 0.49) / 1.4;
                     out[3] = (Vector2d(q[4], q[5]) - Vector2d(std::cosh(0.5 * t), 0.0)).squaredNorm() - 1.21;
                     const Vector2d n = rot(q[2], line_normal(1, 2).x(), line_normal(1, 2).y());
                     out[4] = n.dot(Vector2d(0.3 * t, std::sinh(0.4 * t)) - (c + rot(q[2], 0.1, 0.2)));
                     return out;
                   }});

  // Points on lines fixed in other bodies (PointOnLine.line_body): a rotor's point on a line of a planar
  // body (angle first), a particle on a line of the rotor, a planar body's point on a line of a second
  // planar body, and a fixed ground point on that line. q = (a.th, a.x, a.y, r.th, s.x, s.y, c.x, c.y, c.th).
  cases.push_back({"LinesInBodies",
                   R"pb(
bodies { name: "a" planar { mass: 1.0 inertia: 0.1 angle_first: true } points { name: "slider" local { x: 0.2 y: 0.05 } } }
bodies { name: "r" rotor { inertia: 0.03 pivot { x: -0.1 y: 0.2 } } points { name: "p" local { x: 0.4 y: -0.1 } } }
bodies { name: "s" particle { mass: 0.3 } }
bodies { name: "c" planar { mass: 2.0 inertia: 0.2 } }
constraints { name: "l1" point_on_line { point { body: "r" point: "p" } line_body: "a" line_point { x: 0.3 y: -0.1 } direction { x: -0.6 y: 0.8 } } }
constraints { name: "l2" point_on_line { point { body: "s" } line_body: "r" line_point { x: 0.1 } direction { x: 3 y: -1 } } }
constraints { name: "l3" point_on_line { point { body: "a" point: "slider" } line_body: "c" direction { x: 0 y: 1 } } }
constraints { name: "l4" point_on_line { point { at { x: 0.2 y: 0.3 } } line_body: "c" line_point { x: -0.2 y: 0.1 } direction { x: 1 y: 1 } } }
)pb",
                   9,
                   {false, false, false, false},
                   false,
                   [](const VectorXd& q, const VectorXd&, double) {
                     VectorXd out(4);
                     auto turned = [](double th, const Vector2d& l) { return rot(th, l.x(), l.y()); };
                     const Vector2d a(q[1], q[2]), c(q[6], q[7]), pivot(-0.1, 0.2);
                     const Vector2d rp = pivot + rot(q[3], 0.4, -0.1), slider = a + rot(q[0], 0.2, 0.05);
                     out[0] = turned(q[0], line_normal(-0.6, 0.8)).dot(rp - (a + rot(q[0], 0.3, -0.1)));
                     out[1] = turned(q[3], line_normal(3, -1)).dot(Vector2d(q[4], q[5]) - (pivot + rot(q[3], 0.1, 0.0)));
                     out[2] = turned(q[8], line_normal(0, 1)).dot(slider - c);
                     out[3] = turned(q[8], line_normal(1, 1)).dot(Vector2d(0.2, 0.3) - (c + rot(q[8], -0.2, 0.1)));
                     return out;
                   }});
  // Planar driven translations: a particle at a prescribed distance along an axis fixed in a planar body, and
  // a rotor's point at a prescribed height above a ground point. q = (b.x, b.y, b.th, r.th, p.x, p.y).
  cases.push_back({"DrivenTranslations",
                   R"pb(
bodies { name: "b" planar { mass: 2.0 inertia: 0.05 } points { name: "tip" local { x: 0.3 y: -0.1 } } }
bodies { name: "r" rotor { inertia: 0.02 pivot { x: 0.1 y: -0.2 } } points { name: "rim" local { x: 0.25 y: 0.05 } } }
bodies { name: "p" particle { mass: 0.5 } }
constraints { name: "slide" driven_translation { a { body: "b" point: "tip" } b { body: "p" } axis_a { x: 1 y: 1 } expression: "0.3*sin(2*t)" } }
constraints { name: "lift" driven_translation { a { at { x: 0.5 y: -0.2 } } b { body: "r" point: "rim" } axis_a { y: 2 } expression: "t^2" } }
)pb",
                   6,
                   {false, false},
                   true,
                   [](const VectorXd& q, const VectorXd&, double t) {
                     VectorXd out(2);
                     const Vector2d c(q[0], q[1]);
                     const Vector2d n = rot(q[2], 1 / std::sqrt(2.0), 1 / std::sqrt(2.0));
                     out[0] = n.dot(Vector2d(q[4], q[5]) - (c + rot(q[2], 0.3, -0.1))) - 0.3 * std::sin(2 * t);
                     const Vector2d rim = Vector2d(0.1, -0.2) + rot(q[3], 0.25, 0.05);
                     out[1] = rim.y() + 0.2 - t * t;
                     return out;
                   }});
  return cases;
}

class ConstraintKinds : public ::testing::TestWithParam<KindCase> {
 protected:
  // A random state: q in [-1.5, 1.5], v in [-2, 2], t in [0, 2] (fixed seed per test).
  struct State {
    VectorXd q, v;
    double t;
  };
  static State random_state(std::mt19937& rng, int n) {
    std::uniform_real_distribution<double> time(0.0, 2.0);
    State s{random_vector(rng, n, 1.5), random_vector(rng, n, 2.0), 0.0};
    s.t = time(rng);
    return s;
  }
  static constexpr int kSamples = 25;
};

TEST_P(ConstraintKinds, SizesAndRowKindsAsWritten) {
  // Reference: the scene text (coordinates per body, rows per constraint, knife edges nonholonomic).
  const KindCase& c = GetParam();
  const Model model = model_from_text(c.text);
  EXPECT_EQ(model.n(), c.n);
  ASSERT_EQ(model.m(), static_cast<int>(c.nonholonomic.size()));
  EXPECT_EQ(model.nonholonomic_rows(), c.nonholonomic);
  bool any_nh = false;
  for (bool nh : c.nonholonomic) any_nh = any_nh || nh;
  EXPECT_EQ(model.has_nonholonomic(), any_nh);
  EXPECT_EQ(model.conservative(), !c.rheonomic) << "only a driven angle does work among these constraints";
}

TEST_P(ConstraintKinds, PhiMatchesClosedForm) {
  // Reference: Phi written out from proto/scene.proto's definitions; same operations, so rounding-level.
  const KindCase& c = GetParam();
  const Model model = model_from_text(c.text);
  std::mt19937 rng(1);
  for (int k = 0; k < kSamples; ++k) {
    const State s = random_state(rng, c.n);
    const VectorXd phi = model.phi(s.q, s.v, s.t);
    const VectorXd ref = c.phi_ref(s.q, s.v, s.t);
    ASSERT_EQ(phi.size(), ref.size());
    EXPECT_LE(max_abs(phi - ref), kExactRel * (1 + max_abs(ref)))
        << "q = " << s.q.transpose() << " v = " << s.v.transpose() << " t = " << s.t << "\nphi = " << phi.transpose()
        << "\nref = " << ref.transpose();
  }
}

TEST_P(ConstraintKinds, JacobianMatchesCentralDifference) {
  // Reference: central differences of the model's Phi: wrt q for holonomic rows, wrt v for
  // nonholonomic rows (Phi = A(q) v, B = A). Tolerance: the FD error model at the top of the file.
  const KindCase& c = GetParam();
  const Model model = model_from_text(c.text);
  std::mt19937 rng(2);
  for (int k = 0; k < kSamples; ++k) {
    const State s = random_state(rng, c.n);
    MatrixXd fd(model.m(), c.n);
    for (int j = 0; j < c.n; ++j) {
      const VectorXd e = kFdStep * VectorXd::Unit(c.n, j);
      const VectorXd by_q = (model.phi(s.q + e, s.v, s.t) - model.phi(s.q - e, s.v, s.t)) / (2 * kFdStep);
      const VectorXd by_v = (model.phi(s.q, s.v + e, s.t) - model.phi(s.q, s.v - e, s.t)) / (2 * kFdStep);
      for (int i = 0; i < model.m(); ++i) fd(i, j) = c.nonholonomic[i] ? by_v[i] : by_q[i];
    }
    const MatrixXd B = model.B(s.q, s.t);
    EXPECT_LE(max_abs(B - fd), kFdRel * (1 + max_abs(fd)))
        << "q = " << s.q.transpose() << " t = " << s.t << "\nB =\n" << B << "\nfd =\n" << fd;
  }
}

TEST_P(ConstraintKinds, PhiTMatchesCentralDifferenceInTime) {
  // Reference: (Phi(q, t + d) - Phi(q, t - d)) / 2d; zero rows are compared with an absolute bound.
  const KindCase& c = GetParam();
  const Model model = model_from_text(c.text);
  std::mt19937 rng(3);
  double largest = 0.0;
  for (int k = 0; k < kSamples; ++k) {
    const State s = random_state(rng, c.n);
    const VectorXd fd = (model.phi(s.q, s.v, s.t + kFdStep) - model.phi(s.q, s.v, s.t - kFdStep)) / (2 * kFdStep);
    const VectorXd phi_t = model.phi_t(s.q, s.t);
    largest = std::max(largest, max_abs(fd));
    EXPECT_LE(max_abs(phi_t - fd), kFdRel * (1 + max_abs(fd)))
        << "q = " << s.q.transpose() << " t = " << s.t << "\nphi_t = " << phi_t.transpose() << "\nfd = " << fd.transpose();
  }
  // Not vacuous: a driven angle's f'(t) = 0.5 - 0.6 t + 0.6 t^2 + 1.2 cos(3t + 0.2) is O(1) on
  // [0, 2]; scleronomic scenes have phi_t = 0 exactly.
  EXPECT_EQ(largest >= 0.1, c.rheonomic) << "largest |dPhi/dt| seen: " << largest;
}

TEST_P(ConstraintKinds, GMatchesDerivativeAlongTheMotion) {
  // Reference: along q(s) = q + s v, t(s) = t + s with zero acceleration, Phi_dd = g (holonomic)
  // and Phi_d = g (nonholonomic), so g = d/ds [B(q + s v, t + s) v + phi_t(q + s v, t + s)] at
  // s = 0 for every row (phi_t = 0 for nonholonomic rows), by a central difference in s.
  const KindCase& c = GetParam();
  const Model model = model_from_text(c.text);
  std::mt19937 rng(4);
  double largest = 0.0;
  for (int k = 0; k < kSamples; ++k) {
    const State s = random_state(rng, c.n);
    auto rate = [&](double ds) {
      const VectorXd qs = s.q + ds * s.v;
      return VectorXd(model.B(qs, s.t + ds) * s.v + model.phi_t(qs, s.t + ds));
    };
    const VectorXd fd = (rate(kFdStep) - rate(-kFdStep)) / (2 * kFdStep);
    const VectorXd g = model.g(s.q, s.v, s.t);
    largest = std::max(largest, max_abs(fd));
    EXPECT_LE(max_abs(g - fd), kFdRel * (1 + max_abs(fd)))
        << "q = " << s.q.transpose() << " v = " << s.v.transpose() << " t = " << s.t << "\ng = " << g.transpose()
        << "\nfd = " << fd.transpose();
  }
  // Not vacuous: every scene has rotating points or a driver, so g is O(|v|^2) = O(1).
  EXPECT_GE(largest, 0.1) << "g never left zero";
}

TEST_P(ConstraintKinds, BIsTheVelocityMapOfPhiDot) {
  // Reference: for holonomic rows dPhi/dt along q + s v equals B v + phi_t (chain rule), by a
  // central difference of the closed-form Phi; nonholonomic rows are linear in v: Phi = B v.
  // scene_model::constraint_rate must give that rate (and leave nonholonomic rows out).
  const KindCase& c = GetParam();
  const Model model = model_from_text(c.text);
  std::mt19937 rng(5);
  for (int k = 0; k < kSamples; ++k) {
    const State s = random_state(rng, c.n);
    const VectorXd fd =
        (c.phi_ref(s.q + kFdStep * s.v, s.v, s.t + kFdStep) - c.phi_ref(s.q - kFdStep * s.v, s.v, s.t - kFdStep)) /
        (2 * kFdStep);
    const VectorXd rate = model.B(s.q, s.t) * s.v + model.phi_t(s.q, s.t);
    const VectorXd phi = c.phi_ref(s.q, s.v, s.t);
    // constraint_rate (the velocity-level check's): the same rate on holonomic rows, 0 on nonholonomic ones.
    const VectorXd checked = constraint_rate(model, s.q, s.v, s.t);
    ASSERT_EQ(checked.size(), model.m());
    for (int i = 0; i < model.m(); ++i) {
      if (c.nonholonomic[i]) {
        EXPECT_NEAR(rate[i], phi[i], kExactRel * (1 + std::abs(phi[i]))) << "row " << i;
        EXPECT_EQ(checked[i], 0.0) << "row " << i;
      } else {
        EXPECT_NEAR(rate[i], fd[i], kFdRel * (1 + std::abs(fd[i]))) << "row " << i << " q = " << s.q.transpose();
        EXPECT_NEAR(checked[i], rate[i], kExactRel * (1 + std::abs(rate[i]))) << "row " << i;
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllKinds, ConstraintKinds, ::testing::ValuesIn(kind_cases()),
                         [](const ::testing::TestParamInfo<KindCase>& param) { return param.param.name; });

// ---------------------------------------------------------------------------------------------
// Forces: Q against closed forms, the conservative part of Q against -grad U, dampers dissipate.

// Gravity on a particle, a massive rotor (com off the pivot), a balanced rotor and a planar body
// (angle first). q = (px, py, r1.th, r2.th, b.th, b.x, b.y).
const char* const kGravityScene = R"pb(
bodies { name: "p" particle { mass: 1.5 } }
bodies { name: "r1" rotor { inertia: 0.03 pivot { x: -0.1 y: 0.2 } mass: 0.5 com { x: 0.1 y: 0.02 } } }
bodies { name: "r2" rotor { inertia: 0.04 pivot { x: 0.3 y: 0.1 } } }
bodies { name: "b" planar { mass: 2.0 inertia: 0.1 angle_first: true } }
forces { name: "gravity" gravity { g { x: 0.7 y: -9.81 } } }
)pb";

// Constant loads: point forces on a planar body's point, a rotor's point and a particle; torques
// on a rotor and a planar body. q = (b.x, b.y, b.th, r.th, p.x, p.y).
const char* const kLoadScene = R"pb(
bodies { name: "b" planar { mass: 2.0 inertia: 0.1 } points { name: "tip" local { x: 0.3 y: -0.1 } } }
bodies { name: "r" rotor { inertia: 0.03 pivot { x: 0.2 y: 0.1 } } points { name: "rim" local { x: 0.15 y: 0.05 } } }
bodies { name: "p" particle { mass: 1.0 } }
forces { name: "push_b" point_force { point { body: "b" point: "tip" } force { x: 1.5 y: -2.0 } } }
forces { name: "push_r" point_force { point { body: "r" point: "rim" } force { x: -0.5 y: 3.0 } } }
forces { name: "push_p" point_force { point { body: "p" } force { x: 0.25 y: 0.75 } } }
forces { name: "twist_r" torque { body: "r" torque: 0.8 } }
forces { name: "twist_b" torque { body: "b" torque: -1.3 } }
)pb";

// Springs and dampers: a linear spring-damper from a planar body's point to the ground, another
// from a rotor's point to a particle; torsional spring-dampers rotor-planar and ground-planar.
// q = (b.x, b.y, b.th, r.th, p.x, p.y).
const char* const kSpringScene = R"pb(
bodies { name: "b" planar { mass: 2.0 inertia: 0.1 } points { name: "tip" local { x: 0.3 y: -0.1 } } }
bodies { name: "r" rotor { inertia: 0.03 pivot { x: 0.2 y: 0.1 } } points { name: "rim" local { x: 0.15 y: 0.05 } } }
bodies { name: "p" particle { mass: 1.0 } }
forces { name: "s1" spring { a { body: "b" point: "tip" } b { at { x: -0.5 y: 0.4 } } stiffness: 30 damping: 1.5 rest_length: 0.4 } }
forces { name: "s2" spring { a { body: "r" point: "rim" } b { body: "p" } stiffness: 12 damping: 0.7 rest_length: 0.2 } }
forces { name: "t1" torsional_spring { body_a: "r" body_b: "b" stiffness: 2.0 damping: 0.3 rest_angle: 0.5 } }
forces { name: "t2" torsional_spring { body_b: "b" stiffness: 1.0 damping: 0.2 rest_angle: -0.4 } }
)pb";

// Lengths of the two linear springs of kSpringScene, written out from the scene.
Eigen::Vector2d spring_lengths(const VectorXd& q) {
  const Vector2d tip = Vector2d(q[0], q[1]) + rot(q[2], 0.3, -0.1);
  const Vector2d rim = Vector2d(0.2, 0.1) + rot(q[3], 0.15, 0.05);
  return {(tip - Vector2d(-0.5, 0.4)).norm(), (rim - Vector2d(q[4], q[5])).norm()};
}

// -grad U by central differences.
VectorXd minus_fd_gradient(const Model& model, const VectorXd& q) {
  VectorXd out(q.size());
  for (Eigen::Index j = 0; j < q.size(); ++j) {
    const VectorXd e = kFdStep * VectorXd::Unit(q.size(), j);
    out[j] = -(model.potential_energy(q + e, 0.0) - model.potential_energy(q - e, 0.0)) / (2 * kFdStep);
  }
  return out;
}

class ForceScenes : public ::testing::TestWithParam<const char*> {};

TEST_P(ForceScenes, ConservativePartOfQIsMinusGradientOfPotential) {
  // Reference: -dU/dq by central differences of potential_energy; at v = 0 the dampers vanish,
  // so Q(q, 0, t) is the conservative part. Tolerance: the FD error model (|U| = O(10)).
  const Model model = model_from_text(GetParam());
  std::mt19937 rng(6);
  const VectorXd zero = VectorXd::Zero(model.n());
  for (int k = 0; k < 25; ++k) {
    const VectorXd q = random_vector(rng, model.n(), 1.5);
    const VectorXd Q = model.Q(q, zero, 0.3);
    const VectorXd ref = minus_fd_gradient(model, q);
    EXPECT_LE(max_abs(Q - ref), kFdRel * (1 + max_abs(ref)))
        << "q = " << q.transpose() << "\nQ = " << Q.transpose() << "\n-dU/dq = " << ref.transpose();
    EXPECT_GE(max_abs(ref), 0.1) << "the potential is flat: the test would pass for Q = 0";
  }
}

std::string force_scene_name(const ::testing::TestParamInfo<const char*>& info) {
  static const char* const kNames[] = {"Gravity", "Loads", "Springs"};
  return kNames[info.index];
}

INSTANTIATE_TEST_SUITE_P(Forces, ForceScenes, ::testing::Values(kGravityScene, kLoadScene, kSpringScene),
                         force_scene_name);

TEST(Forces, GravityMatchesClosedForm) {
  // Reference: Q = sum m g . dp_com/dq and U = -sum m g . p_com, written out from kGravityScene;
  // the balanced rotor r2 (mass 0) gets nothing. Same operations: rounding-level tolerance.
  const Model model = model_from_text(kGravityScene);
  ASSERT_EQ(model.n(), 7);
  const Vector2d g(0.7, -9.81);
  std::mt19937 rng(7);
  for (int k = 0; k < 10; ++k) {
    const VectorXd q = random_vector(rng, 7, M_PI);
    const VectorXd v = random_vector(rng, 7, 2.0);
    VectorXd ref(7);
    const Vector2d com_rate = rot(q[2] + M_PI / 2, 0.1, 0.02);  // d/dth of R(th) c
    ref << 1.5 * g.x(), 1.5 * g.y(), 0.5 * g.dot(com_rate), 0.0, 0.0, 2.0 * g.x(), 2.0 * g.y();
    const VectorXd Q = model.Q(q, v, 0.0);
    EXPECT_LE(max_abs(Q - ref), kExactRel * (1 + max_abs(ref))) << "Q = " << Q.transpose() << "\nref = " << ref.transpose();
    EXPECT_EQ(Q[3], 0.0) << "the balanced rotor must feel no gravity";
    const double u_ref = -1.5 * g.dot(Vector2d(q[0], q[1])) -
                         0.5 * g.dot(Vector2d(-0.1, 0.2) + rot(q[2], 0.1, 0.02)) - 2.0 * g.dot(Vector2d(q[5], q[6]));
    EXPECT_NEAR(model.potential_energy(q, 0.0), u_ref, kExactRel * (1 + std::abs(u_ref)));
  }
}

TEST(Forces, LoadsMatchClosedForm) {
  // Reference: Q = J^T F for each point force plus the torques, written out from kLoadScene.
  const Model model = model_from_text(kLoadScene);
  ASSERT_EQ(model.n(), 6);
  std::mt19937 rng(8);
  for (int k = 0; k < 10; ++k) {
    const VectorXd q = random_vector(rng, 6, M_PI);
    const VectorXd v = random_vector(rng, 6, 2.0);
    VectorXd ref = VectorXd::Zero(6);
    const Vector2d fb(1.5, -2.0), fr(-0.5, 3.0), fp(0.25, 0.75);
    ref[0] += fb.x();
    ref[1] += fb.y();
    ref[2] += fb.dot(rot(q[2] + M_PI / 2, 0.3, -0.1)) - 1.3;
    ref[3] += fr.dot(rot(q[3] + M_PI / 2, 0.15, 0.05)) + 0.8;
    ref[4] += fp.x();
    ref[5] += fp.y();
    const VectorXd Q = model.Q(q, v, 0.0);
    EXPECT_LE(max_abs(Q - ref), kExactRel * (1 + max_abs(ref))) << "Q = " << Q.transpose() << "\nref = " << ref.transpose();
  }
}

TEST(Forces, DampersDissipateAtTheRateOfTheirDampingCoefficients) {
  // Reference: the damping part Q_d = Q(q, v) - Q(q, 0) has power v . Q_d = -sum c_i (dl_i/dt)^2
  // - sum c_j (dr_j/dt)^2: dl/dt of each linear spring by a central difference of its closed-form
  // length along q + s v (FD error model), dr/dt = v_b - v_a exactly. It must also be < 0.
  const Model model = model_from_text(kSpringScene);
  ASSERT_EQ(model.n(), 6);
  std::mt19937 rng(9);
  for (int k = 0; k < 25; ++k) {
    const VectorXd q = random_vector(rng, 6, 1.5);
    const VectorXd v = random_vector(rng, 6, 2.0);
    const VectorXd Q_d = model.Q(q, v, 0.0) - model.Q(q, VectorXd::Zero(6), 0.0);
    const double power = v.dot(Q_d);
    const Eigen::Vector2d l_rate =
        (spring_lengths(q + kFdStep * v) - spring_lengths(q - kFdStep * v)) / (2 * kFdStep);
    const double r1_rate = v[2] - v[3];  // t1: body_a r, body_b b
    const double r2_rate = v[2];         // t2: body_a ground, body_b b
    const double ref = -1.5 * l_rate[0] * l_rate[0] - 0.7 * l_rate[1] * l_rate[1] - 0.3 * r1_rate * r1_rate -
                       0.2 * r2_rate * r2_rate;
    EXPECT_LT(power, 0.0) << "dampers must dissipate: v.Q_d = " << power << " at v = " << v.transpose();
    EXPECT_NEAR(power, ref, kFdRel * (1 + std::abs(ref))) << "q = " << q.transpose() << " v = " << v.transpose();
  }
}

TEST(Forces, SpringToAMovingPointMatchesClosedForm) {
  // Reference: proto/scene.proto's spring, T = k (|d| - L0) + c u . dd with d = p - P(t), dd = v - P'(t), force
  // -T u on the particle, written out for P(t) = (0.5 sin 2t, 1 + 0.1 t^2); U = k (|d| - L0)^2 / 2 at that t.
  const Model model = model_from_text(R"pb(
bodies { name: "p" particle { mass: 1.0 } }
forces { name: "s" spring { a { body: "p" } b { at_t { x: "0.5*sin(2*t)" y: "1 + 0.1*t^2" } } stiffness: 30 damping: 1.5 rest_length: 0.4 } }
)pb");
  std::mt19937 rng(9);
  for (int k = 0; k < 10; ++k) {
    const VectorXd q = random_vector(rng, 2, 1.5), v = random_vector(rng, 2, 2.0);
    const double t = 0.3 * k;
    const Vector2d P(0.5 * std::sin(2 * t), 1 + 0.1 * t * t), Pd(std::cos(2 * t), 0.2 * t);
    const Vector2d d = Vector2d(q[0], q[1]) - P;
    const Vector2d u = d / d.norm();
    const double tension = 30 * (d.norm() - 0.4) + 1.5 * u.dot(Vector2d(v[0], v[1]) - Pd);
    const Vector2d ref = -tension * u;
    const VectorXd Q = model.Q(q, v, t);
    EXPECT_LE((Q - ref).norm(), kExactRel * (1 + ref.norm())) << "t = " << t << " Q = " << Q.transpose() << " ref = " << ref.transpose();
    const double U = 15 * (d.norm() - 0.4) * (d.norm() - 0.4);
    EXPECT_NEAR(model.potential_energy(q, t), U, kExactRel * (1 + U));
  }
  EXPECT_FALSE(model.conservative());
}

TEST(Forces, TorsionalSpringMatchesClosedForm) {
  // Reference: tau = -k (r - r0) - c rd on r = th_b - th_a, +tau on b, -tau on a (proto/scene.proto).
  const Model model = model_from_text(R"pb(
bodies { name: "r" rotor { inertia: 0.03 } }
bodies { name: "b" planar { mass: 2.0 inertia: 0.1 angle_first: true } }
forces { name: "t1" torsional_spring { body_a: "r" body_b: "b" stiffness: 2.0 damping: 0.3 rest_angle: 0.5 } }
)pb");
  VectorXd q(4), v(4);
  q << 0.2, 1.1, 0.0, 0.0;  // r = 0.9
  v << -0.5, 0.25, 1.0, 1.0;  // rd = 0.75
  const double tau = -2.0 * (0.9 - 0.5) - 0.3 * 0.75;  // -1.025 N m
  VectorXd ref(4);
  ref << -tau, tau, 0.0, 0.0;
  const VectorXd Q = model.Q(q, v, 0.0);
  EXPECT_LE(max_abs(Q - ref), 1e-15) << "Q = " << Q.transpose() << "\nref = " << ref.transpose();
  EXPECT_NEAR(model.potential_energy(q, 0.0), 0.5 * 2.0 * 0.4 * 0.4, 1e-15);
}

TEST(Forces, ConservativeFlagFollowsDampersAndDrivers) {
  // Reference: Model::conservative() is false exactly when a damper (damping > 0) or a driven
  // angle does work (model.hpp); springs without damping, loads, locks and knife edges conserve.
  struct Case {
    const char* name;
    const char* forces_and_constraints;
    bool conservative;
  };
  const std::string bodies = R"pb(
bodies { name: "b" planar { mass: 2.0 inertia: 0.1 } }
bodies { name: "r" rotor { inertia: 0.03 } }
)pb";
  const Case cases[] = {
      {"gravity", R"pb(forces { name: "g" gravity { g { y: -9.81 } } })pb", true},
      {"spring k only", R"pb(forces { name: "s" spring { a { body: "b" } b { at { x: 1 } } stiffness: 3 } })pb", true},
      {"spring damper", R"pb(forces { name: "s" spring { a { body: "b" } b { at { x: 1 } } stiffness: 3 damping: 0.1 } })pb",
       false},
      {"torsional k only", R"pb(forces { name: "t" torsional_spring { body_a: "r" body_b: "b" stiffness: 1 } })pb", true},
      {"torsional damper", R"pb(forces { name: "t" torsional_spring { body_a: "r" body_b: "b" damping: 0.2 } })pb", false},
      {"loads and lock",
       R"pb(forces { name: "f" point_force { point { body: "b" } force { x: 1 } } }
            forces { name: "tq" torque { body: "r" torque: 2 } }
            constraints { name: "l" angle_lock { body_a: "r" body_b: "b" } })pb",
       true},
      {"knife edge", R"pb(constraints { name: "k" knife_edge { body: "b" } })pb", true},
      {"driven angle poly", R"pb(constraints { name: "d" driven_angle { body_b: "r" poly: [0, 2] } })pb", false},
      {"driven angle sinusoid", R"pb(constraints { name: "d" driven_angle { body_b: "r" amplitude: 0.1 omega: 1 } })pb",
       false},
      {"driven angle expression", R"pb(constraints { name: "d" driven_angle { body_b: "r" expression: "sin(t)" } })pb", false},
      {"constant expression", R"pb(constraints { name: "d" driven_angle { body_b: "r" expression: "2*pi/3" } })pb", true},
      {"pin to a moving point", R"pb(constraints { name: "p" revolute { a { body: "b" } b { at_t { x: "t" } } } })pb", false},
      {"pin to a still path", R"pb(constraints { name: "p" revolute { a { body: "b" } b { at_t { x: "1" y: "2*pi" } } } })pb",
       true},  // an at_t without t is a fixed point
      {"spring to a moving point", R"pb(forces { name: "s" spring { a { body: "b" } b { at_t { y: "t" } } stiffness: 3 } })pb",
       false},
      {"line in a body", R"pb(constraints { name: "l" point_on_line { point { at { x: 1 } } line_body: "b" direction { x: 1 } } })pb",
       true},
  };
  for (const Case& c : cases) {
    const Model model = model_from_text(bodies + c.forces_and_constraints);
    EXPECT_EQ(model.conservative(), c.conservative) << c.name;
  }
}

// ---------------------------------------------------------------------------------------------
// consistent_initial_state: closed forms of the pendulum (scenes/pendulum.pbtxt: m = 1, L = 1,
// g = 9.81, Phi = x^2 + y^2 - L^2, B = 2 q^T). S = 4 |q|^2 = 4; lambda = (B M^-1 Q + g)/S.

TEST(ConsistentInitialState, PendulumHorizontalAtRest) {
  // At (1, 0) at rest: B = (2, 0) is orthogonal to gravity, so lambda = 0 and a = (0, -g).
  const Model model(load_scene_file(test::source_path("scenes/pendulum.pbtxt")).description());
  const InitialState s = consistent_initial_state(model, Eigen::Vector2d(1.0, 0.0), Eigen::Vector2d::Zero(), 0.0);
  ASSERT_EQ(s.lambda.size(), 1);
  EXPECT_LE(s.lambda.norm(), 1e-12) << "lambda = " << s.lambda.transpose();
  EXPECT_LE((s.a - Eigen::Vector2d(0.0, -9.81)).norm(), 1e-12) << "a = " << s.a.transpose();
}

TEST(ConsistentInitialState, PendulumHangingAtRest) {
  // At (0, -1) at rest: lambda = m g / (2 L) = 4.905 N/m, force -B^T lambda = (0, 9.81), a = 0.
  const Model model(load_scene_file(test::source_path("scenes/pendulum.pbtxt")).description());
  const Eigen::Vector2d q(0.0, -1.0);
  const InitialState s = consistent_initial_state(model, q, Eigen::Vector2d::Zero(), 0.0);
  ASSERT_EQ(s.lambda.size(), 1);
  EXPECT_NEAR(s.lambda[0], 4.905, 1e-12 * 4.905);
  const VectorXd force = -model.B(q, 0.0).transpose() * s.lambda;
  EXPECT_LE((force - Eigen::Vector2d(0.0, 9.81)).norm(), 1e-12) << "constraint force " << force.transpose();
  EXPECT_LE(s.a.norm(), 1e-12) << "a = " << s.a.transpose();
}

TEST(ConsistentInitialState, PendulumHangingMovingCarriesCentripetalLoad) {
  // At (0, -1) with v = (1, 0): g = 2 |v|^2 = 2, lambda = (19.62 + 2) / 4 = 5.405 N/m; the rod
  // tension 2 lambda = m (g + v^2 / L) = 10.81 N; a = (0, v^2 / L) = (0, 1) (centripetal).
  const Model model(load_scene_file(test::source_path("scenes/pendulum.pbtxt")).description());
  const InitialState s = consistent_initial_state(model, Eigen::Vector2d(0.0, -1.0), Eigen::Vector2d(1.0, 0.0), 0.0);
  ASSERT_EQ(s.lambda.size(), 1);
  EXPECT_NEAR(s.lambda[0], 5.405, 1e-12 * 5.405);
  EXPECT_LE((s.a - Eigen::Vector2d(0.0, 1.0)).norm(), 1e-12) << "a = " << s.a.transpose();
}

TEST(ConsistentInitialState, DuplicatedRowSplitsLambdaEqually) {
  // The pendulum row written twice: S = 4 [1 1; 1 1] is singular; the min-norm solution splits the
  // single-row value 4.905 into two equal halves 2.4525 (model.hpp). COD: rounding-level error.
  LoadedScene loaded = load_scene_file(test::source_path("scenes/pendulum.pbtxt"));
  scene::Constraint copy = loaded.scene.constraints(0);
  copy.set_name("rod_copy");
  *loaded.scene.add_constraints() = copy;
  const Model model(loaded.description());
  ASSERT_EQ(model.m(), 2);
  const InitialState s = consistent_initial_state(model, Eigen::Vector2d(0.0, -1.0), Eigen::Vector2d::Zero(), 0.0);
  ASSERT_EQ(s.lambda.size(), 2);
  EXPECT_NEAR(s.lambda[0], s.lambda[1], 1e-12 * 4.905) << "lambda = " << s.lambda.transpose();
  EXPECT_NEAR(s.lambda[0], 4.905 / 2, 1e-12 * 4.905) << "lambda = " << s.lambda.transpose();
  EXPECT_NEAR(s.lambda[1], 4.905 / 2, 1e-12 * 4.905) << "lambda = " << s.lambda.transpose();
  EXPECT_LE(s.a.norm(), 1e-12) << "a = " << s.a.transpose();
}

TEST(ConsistentInitialState, CrankSatisfiesTheIndexOneSystem) {
  // Reference: the definition [M B^T; B 0][a; lambda] = [Q; -g], checked as residuals at the
  // scene's initial state; the crank's B has full row rank, so both rows must hold to rounding.
  const Model model(load_scene_file(test::source_path("scenes/slider_crank.pbtxt")).description());
  const VectorXd q = model.initial_q(), v = model.initial_v();
  const InitialState s = consistent_initial_state(model, q, v, 0.0);
  const MatrixXd B = model.B(q, 0.0);
  const VectorXd Q = model.Q(q, v, 0.0);
  const VectorXd r1 = model.mass().cwiseProduct(s.a) + B.transpose() * s.lambda - Q;
  const VectorXd r2 = B * s.a + model.g(q, v, 0.0);
  EXPECT_LE(r1.norm(), 1e-12 * (1 + Q.norm())) << "dynamics residual " << r1.transpose();
  EXPECT_LE(r2.norm(), 1e-12 * (1 + s.a.norm())) << "acceleration constraint residual " << r2.transpose();
}

// ---------------------------------------------------------------------------------------------
// Size errors (STYLE.md: "where: what has got entries, expected N").

TEST(ModelSizes, WrongSizeStateThrowsWithExpectedCount) {
  // Reference: the pendulum has n = 2; a q of 3 entries is a caller error naming "expected 2".
  const Model model(load_scene_file(test::source_path("scenes/pendulum.pbtxt")).description());
  const VectorXd q3 = VectorXd::Zero(3), v2 = VectorXd::Zero(2);
  try {
    (void)model.phi(q3, v2, 0.0);
    ADD_FAILURE() << "Model::phi accepted q of 3 entries";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("expected 2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("Model::phi"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("has 3 entries"), std::string::npos) << e.what();
  }
  // The other evaluators check their sizes the same way.
  EXPECT_THROW((void)model.B(q3, 0.0), std::invalid_argument);
  EXPECT_THROW((void)model.Q(q3, v2, 0.0), std::invalid_argument);
  EXPECT_THROW((void)model.Q(v2, q3, 0.0), std::invalid_argument);
  EXPECT_THROW((void)model.phi(v2, q3, 0.0), std::invalid_argument);
  EXPECT_THROW((void)model.phi_t(q3, 0.0), std::invalid_argument);
  EXPECT_THROW((void)model.g(q3, v2, 0.0), std::invalid_argument);
  EXPECT_THROW((void)model.g(v2, q3, 0.0), std::invalid_argument);
  EXPECT_THROW((void)model.kinetic_energy(q3), std::invalid_argument);
  EXPECT_THROW((void)model.potential_energy(q3, 0.0), std::invalid_argument);
}

TEST(ModelEnergy, KineticEnergyIsHalfVMv) {
  // Reference: the crank's M = diag(J1, J2, m, m) = diag(0.01, 0.01333, 1, 1) (scene header).
  const Model model(load_scene_file(test::source_path("scenes/slider_crank.pbtxt")).description());
  Eigen::Vector4d v(2.0, -1.0, 0.5, 0.25);
  const double ref = 0.5 * (0.01 * 4.0 + 0.013333333333333334 * 1.0 + 0.25 + 0.0625);
  EXPECT_NEAR(model.kinetic_energy(v), ref, 1e-15);
  Eigen::Vector4d mass_ref(0.01, 0.013333333333333334, 1.0, 1.0);
  EXPECT_LE((model.mass() - mass_ref).cwiseAbs().maxCoeff(), 1e-15) << "mass = " << model.mass().transpose();
  EXPECT_LE((model.inv_mass() - mass_ref.cwiseInverse()).cwiseAbs().maxCoeff(), 1e-13);
}

// The active set is a value beside the model's constant elements: changed() computes one without
// touching the model, set_active() switches a model (its copies, which share the elements, keep
// theirs), and the scene's own set is still there (three-link A: 3 pins on, 3 locks off).
TEST(ActiveSet, IsAValueBesideTheConstantElements) {
  Model model(load_scene_file(test::source_path("scenes/three_link_deploy_a.pbtxt")).description());
  const ActiveSet start = model.active();
  EXPECT_EQ(start, model.initial_active());
  EXPECT_EQ(start.constraints, (std::vector<bool>{true, true, true, false, false, false}));
  const int m0 = model.m();
  const Model copy = model;
  const ActiveSet locked = model.changed({"lock_wall"}, {}, {}, {});
  EXPECT_EQ(model.active(), start);  // changed() computes, it does not switch
  model.set_active(locked);
  EXPECT_EQ(model.m(), m0 + 1);  // an angle lock is one row
  EXPECT_EQ(model.row_names().back(), "lock_wall");
  EXPECT_EQ(copy.m(), m0);  // the copy keeps its own active set
  EXPECT_EQ(copy.active(), start);
  model.set_active(start);  // and back: the same rows as at the start
  EXPECT_EQ(model.active_row_ids(), copy.active_row_ids());
  EXPECT_THROW(model.set_active(ActiveSet{{true}, {}}), std::invalid_argument);
  EXPECT_THROW((void)model.changed({"no_such_lock"}, {}, {}, {}), SceneError);
}

}  // namespace
}  // namespace stagger::scene_model

namespace stagger::scene_model {
namespace {

// Model::point_position (the report's geometry) against the crank's closed form (scenes/slider_crank.pbtxt:
// crank pin at r (cos theta, sin theta), r = 0.1 m, pivot at the origin; rod ends at (x, y) -/+ 0.2 (cos phi, sin phi)),
// at an arbitrary q; the ground point is its `at`; unknown names are refused naming them.
TEST(PointPosition, MatchesTheCranksClosedForm) {
  const LoadedScene loaded = load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const Model model(loaded.description());
  const VectorXd q = (VectorXd(4) << 0.7, -0.3, 0.25, 0.04).finished();  // theta, phi, x, y
  auto at = [&](const std::string& body, const std::string& point) {
    desc::PointRef ref;
    ref.body = body;
    ref.point = point;
    return model.point_position(ref, q, 0.0);
  };
  const Vector2d pin = at("crank", "pin"), pivot = at("crank", "");
  const Vector2d crank_end = at("rod", "crank_end"), slider_end = at("rod", "slider_end"), com = at("rod", "");
  EXPECT_LE((pin - Vector2d(0.1 * std::cos(0.7), 0.1 * std::sin(0.7))).norm(), kExactRel) << pin.transpose();
  EXPECT_LE(pivot.norm(), kExactRel) << pivot.transpose();
  const Vector2d half(0.2 * std::cos(-0.3), 0.2 * std::sin(-0.3));
  EXPECT_LE((crank_end - (Vector2d(0.25, 0.04) - half)).norm(), kExactRel) << crank_end.transpose();
  EXPECT_LE((slider_end - (Vector2d(0.25, 0.04) + half)).norm(), kExactRel) << slider_end.transpose();
  EXPECT_LE((com - Vector2d(0.25, 0.04)).norm(), kExactRel) << com.transpose();
  desc::PointRef ground;
  ground.at = desc::Vec2{1.5, -2.0};
  EXPECT_EQ(model.point_position(ground, q, 0.0), Vector2d(1.5, -2.0));  // a ground point is its `at`, exactly
  desc::PointRef bad;
  bad.body = "rod";
  bad.point = "nowhere";
  try {
    (void)model.point_position(bad, q, 0.0);
    ADD_FAILURE() << "an unknown point was accepted";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("nowhere"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)model.point_position(ground, VectorXd::Zero(3), 0.0), std::invalid_argument);
}

TEST(ProjectPosition, MovesThePendulumRadiallyOntoItsCircle) {
  // Reference: the pendulum (a particle, |p|^2 = L^2 with L = 1, equal masses on x and y) projected along
  // M^-1 B^T = its radial direction lands on L p / |p| (the closest point of the circle); a chain of 100
  // (m > kDenseMaxRows: the sparse branch) ends with max |Phi| <= 1e-13 m^2 and moved by the perturbation's size.
  const Model pendulum(load_scene_file(test::source_path("scenes/pendulum.pbtxt")).description());
  VectorXd q(2);
  q << 0.7, -0.9;
  const VectorXd closest = q / q.norm();
  const double left = project_position(pendulum, q, 0.0, 1e-14, 6);
  EXPECT_LE(left, 1e-14);
  EXPECT_LE((q - closest).cwiseAbs().maxCoeff(), 1e-14) << q.transpose();
  const Model chain(chain_scene(100).description());
  ASSERT_GT(chain.m(), kDenseMaxRows);
  VectorXd qc = chain.initial_q() + 1e-4 * VectorXd::LinSpaced(chain.n(), -1.0, 1.0);
  const VectorXd before = qc;
  EXPECT_LE(project_position(chain, qc, 0.0, 1e-13, 4), 1e-13);
  EXPECT_LE(chain.phi(qc, VectorXd::Zero(chain.n()), 0.0).cwiseAbs().maxCoeff(), 1e-13);
  EXPECT_GT((qc - before).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_LT((qc - before).cwiseAbs().maxCoeff(), 1e-3);
}

}  // namespace
}  // namespace stagger::scene_model
