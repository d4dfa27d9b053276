// --extrapolate: Richardson over the runs at h and h/2. The trapezoid's global error expands in
// even powers of h, so the combination is of order 4 on smooth scenes: measured against the
// high-accuracy references of tests/reference/.
#include <cmath>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

const std::string kTight = " --constraint-solver staggered --eps 1e-10 --tol 1e-12 --max-passes 20 --output-interval 0.02";

Summary extrapolated_run(const std::string& scene, double h, const std::string& transport, const std::string& out,
                         int levels = 2) {
  const CommandResult r = run_coordinator("--scene " + source_path("scenes/" + scene + ".pbtxt") + kTight +
                                              " --step " + std::to_string(h) + " --transport " + transport +
                                              " --extrapolate " + std::to_string(levels) + " --reference " +
                                              source_path("tests/reference/ref_" + scene + ".csv"),
                                          out);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  return Summary(out + "/summary.json");
}

// Pendulum and crank, 10 s: the extrapolated error is far below the fine run's own, and halving h
// divides it by about 16 (order 4). Measured: pendulum 3.85e-6 at h = 0.01 (the h/2 run alone: 1.43e-3),
// 2.44e-7 at 0.005; crank 2.02e-5 at 0.01 (4.95e-3 alone), 1.37e-6 at 0.005.
TEST(Extrapolation, OrderFourOnThePendulumAndTheCrank) {
  struct Case {
    const char* scene;
    double bound_coarse, bound_fine;
  };
  for (const Case& c : {Case{"pendulum", 5e-6, 4e-7}, Case{"slider_crank", 3e-5, 2.5e-6}}) {
    const std::string out = fresh_dir(std::string("extrapolate-") + c.scene);
    // Through the real module processes (two pairs, one after the other), then in-process.
    const Summary coarse = extrapolated_run(c.scene, 0.01, "ipc", out + "/a");
    const Summary fine = extrapolated_run(c.scene, 0.005, "direct", out + "/b");
    EXPECT_EQ(coarse.text("status"), "ok");
    EXPECT_EQ(coarse.text("extrapolation"), "richardson-2");
    EXPECT_EQ(coarse.number("steps"), 1000 + 2000) << c.scene;
    const double e1 = coarse.number("trajectory_error_max"), e2 = fine.number("trajectory_error_max");
    EXPECT_LT(e1, c.bound_coarse) << c.scene;
    EXPECT_LT(e2, c.bound_fine) << c.scene;
    EXPECT_GT(e1 / e2, 12.0) << c.scene << ": order " << std::log2(e1 / e2);
    // Each run alone, as written beside the combination, is second order and far less accurate.
    const Summary alone(out + "/a/h2/summary.json");
    EXPECT_GT(alone.number("trajectory_error_max"), 100 * e1) << c.scene;
    EXPECT_EQ(alone.number("steps"), 2000);
    // Phi is evaluated at the extrapolated q: below the h/2 run's own violation on these scenes.
    EXPECT_LT(coarse.number("max_constraint_violation"), alone.number("max_constraint_violation")) << c.scene;
    EXPECT_TRUE(std::filesystem::exists(out + "/a/trajectory.csv"));
  }
}

// Three levels (h, h/2, h/4; Romberg, order 6): from h = 0.02, 3,500 steps in all. Measured: pendulum
// 4.4e-8, crank 1.1e-6, where two levels from h = 0.01 (3,000 steps) give 3.9e-6 and 2.0e-5.
TEST(Extrapolation, ThreeLevelsOrderSix) {
  const std::string out = fresh_dir("extrapolate-3");
  const Summary p = extrapolated_run("pendulum", 0.02, "direct", out + "/p", 3);
  EXPECT_EQ(p.text("extrapolation"), "richardson-3");
  EXPECT_EQ(p.number("steps"), 500 + 1000 + 2000);
  EXPECT_LT(p.number("trajectory_error_max"), 1e-7);
  const Summary c = extrapolated_run("slider_crank", 0.02, "direct", out + "/c", 3);
  EXPECT_LT(c.number("trajectory_error_max"), 2e-6);
  EXPECT_TRUE(std::filesystem::exists(out + "/c/h4/trajectory.csv"));
}

// A scene with events has no smooth error expansion across them: refused before anything runs.
TEST(Extrapolation, RefusedForScenesWithEvents) {
  const std::string out = fresh_dir("extrapolate-events");
  const CommandResult r =
      run_coordinator("--scene " + source_path("scenes/three_link_deploy_a.pbtxt") + " --extrapolate 2", out);
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--extrapolate: the scene has events"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace stagger::test
