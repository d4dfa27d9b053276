// EventMonitor::first_crossing (docs/method.md 5.12): the crossing of an event's residual on the cubic
// Hermite of q over a step.
#include "stagger_core/events.hpp"

#include <cmath>

#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "test_support.hpp"

namespace stagger::scene_model {
namespace {

// three_link_deploy_a: q = (x1, y1, th1, x2, y2, th2, x3, y3, th3); the first event is th1 crossing 0.
struct ThreeLink {
  LoadedScene loaded = load_scene_file(test::source_path("scenes/three_link_deploy_a.pbtxt"));
  Model model{loaded.description()};
  EventMonitor events{loaded.description(), model};
};

TEST(Events, FirstCrossingOfALinearMotion) {
  ThreeLink s;
  const Eigen::VectorXd q0 = s.model.initial_q();
  Eigen::VectorXd q1 = q0;
  q1[2] = -0.2;  // th1 from pi/3 to -0.2: the only residual that changes sign
  const double h = 0.05;
  const Eigen::VectorXd v = (q1 - q0) / h;  // the Hermite of a linear motion is that line
  const double s_exact = q0[2] / (q0[2] - q1[2]);
  EXPECT_NEAR(s.events.first_crossing(q0, v, q1, v, h), s_exact, 1e-13);
  // No crossing: -1; a fired event is not located again.
  EXPECT_EQ(s.events.first_crossing(q0, v, q0, v, h), -1.0);
  (void)s.events.update(q0, q1, s.model);
  EXPECT_EQ(s.events.first_crossing(q0, v, q1, v, h), -1.0);
}

// th1(s) = (s - 0.3)(s - 2)(s + 1) over a step of h = 1: the Hermite is exact for a cubic, the first root is 0.3.
TEST(Events, FirstCrossingOfACubicIsExact) {
  ThreeLink s;
  const Eigen::VectorXd q0 = s.model.initial_q();
  Eigen::VectorXd q1 = q0, v0 = Eigen::VectorXd::Zero(q0.size()), v1 = v0;
  Eigen::VectorXd a = q0;
  a[2] = 0.6;  // th1(0)
  q1[2] = -1.4;  // th1(1)
  v0[2] = -1.7;  // th1'(0)
  v1[2] = -1.3;  // th1'(1)
  EXPECT_NEAR(s.events.first_crossing(a, v0, q1, v1, 1.0), 0.3, 1e-13);
  // A residual that dips through 0 and back within the step is located too, although the ends have one sign.
  Eigen::VectorXd b = q0, c = q0, w0 = v0, w1 = v0;
  b[2] = 0.1;   // th1(s) = 0.1 - s + s^2 = (s - 0.5)^2 - 0.15: roots 0.1127 and 0.8873
  c[2] = 0.1;
  w0[2] = -1.0;
  w1[2] = 1.0;
  EXPECT_NEAR(s.events.first_crossing(b, w0, c, w1, 1.0), 0.5 - std::sqrt(0.15), 1e-13);
}

// With the accelerations at both ends the quintic Hermite: exact for a quintic, th1(s) = (s - 0.3)(s - 2)(s + 1)(s^2 + 1)
// over h = 1 (first root 0.3), which the cubic of the same ends misses (it puts the crossing at 0.2766).
TEST(Events, FirstCrossingWithAccelerationsIsExactForAQuintic) {
  ThreeLink s;
  const Eigen::VectorXd q0 = s.model.initial_q();
  Eigen::VectorXd p0 = q0, p1 = q0, v0 = Eigen::VectorXd::Zero(q0.size()), v1 = v0, a0 = v0, a1 = v0;
  // f = (s^3 - 1.3 s^2 - 1.7 s + 0.6)(s^2 + 1) = s^5 - 1.3 s^4 - 0.7 s^3 - 0.7 s^2 - 1.7 s + 0.6
  p0[2] = 0.6;   // f(0)
  p1[2] = -2.8;  // f(1) = 1 - 1.3 - 0.7 - 0.7 - 1.7 + 0.6
  v0[2] = -1.7;  // f'(0)
  v1[2] = -5.4;  // f'(1) = 5 - 5.2 - 2.1 - 1.4 - 1.7
  a0[2] = -1.4;  // f''(0)
  a1[2] = -1.2;  // f''(1) = 20 - 15.6 - 4.2 - 1.4
  EXPECT_NEAR(s.events.first_crossing(p0, v0, p1, v1, 1.0, &a0, &a1), 0.3, 1e-13);
  EXPECT_GT(std::abs(s.events.first_crossing(p0, v0, p1, v1, 1.0) - 0.3), 1e-3);
}

}  // namespace
}  // namespace stagger::scene_model
