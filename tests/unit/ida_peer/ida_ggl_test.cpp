// The IDA-GGL peer (ida_peer/src/ida_ggl.cpp) against the reference trajectories (tests/reference/:
// DOP853, rtol 1e-13, every 0.01 s), the knife edge's closed form (METHOD.md 3b), the engine's lock
// events on the three-link deployment, and the range of tolerances issue 10 asks for (1e-3 to 1e-12,
// where it used to stop at t = 0 with IDA_CONV_FAIL below 1e-9 on the crank).
// Bounds: the figure measured on this machine (in the comment), times about 10.
#include "ida_peer/ida_ggl.hpp"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "coordinator/builtin_modules.hpp"
#include "coordinator/run.hpp"
#include "scene_io/scene.hpp"
#include "test_support.hpp"

namespace stagger::ida_peer {
namespace {

scene_model::LoadedScene scene(const std::string& name) {
  return scene_model::load_scene_file(test::source_path("scenes/" + name + ".pbtxt"));
}

Result run_with_reference(const std::string& name, double rtol) {
  return run_ida_ggl(scene(name), rtol, std::nullopt, test::source_path("tests/reference/ref_" + name + ".csv"));
}

// Pendulum, 10 s, max abs q error at the reference's rows (measured: 1.17e-4 at rtol 1e-6, 5.1e-10 at
// 1e-12).
TEST(IdaGgl, PendulumFollowsTheReference) {
  const Result loose = run_with_reference("pendulum", 1e-6);
  ASSERT_EQ(loose.status, "ok");
  ASSERT_TRUE(loose.trajectory_error_max.has_value()) << "the reference rows were not matched";
  EXPECT_LE(*loose.trajectory_error_max, 1.2e-3);
  const Result tight = run_with_reference("pendulum", 1e-12);
  ASSERT_EQ(tight.status, "ok");
  ASSERT_TRUE(tight.trajectory_error_max.has_value());
  EXPECT_LE(*tight.trajectory_error_max, 5e-9);
  // Energy is conserved by the scene (measured drift 1.5e-9 at 1e-12).
  ASSERT_TRUE(tight.max_energy_drift.has_value());
  EXPECT_LE(*tight.max_energy_drift, 2e-8);
}

// The crank, 10 s (measured: 1.73e-3 at rtol 1e-6, 5.5e-8 at 1e-12; before issue 10 IDA stopped at
// t = 0 with flag -4 for rtol <= 1e-10).
TEST(IdaGgl, SliderCrankFollowsTheReference) {
  const Result loose = run_with_reference("slider_crank", 1e-6);
  ASSERT_EQ(loose.status, "ok");
  ASSERT_TRUE(loose.trajectory_error_max.has_value());
  EXPECT_LE(*loose.trajectory_error_max, 2e-2);
  const Result tight = run_with_reference("slider_crank", 1e-12);
  ASSERT_EQ(tight.status, "ok");
  ASSERT_TRUE(tight.trajectory_error_max.has_value());
  EXPECT_LE(*tight.trajectory_error_max, 5e-7);
}

// The knife edge (nonholonomic, velocity-level row only) against its closed form, METHOD.md 3b:
// theta = w t, x = c sin^2(w t), y = c (w t - sin(w t) cos(w t)), c = g sin(alpha) / (2 w^2), with
// g sin(alpha) = 2.899053227347741 (the scene's downhill gravity) and w = 2 rad/s (its initial omega).
// Measured: 2.7e-5 at rtol 1e-6, 2.0e-10 at 1e-12.
TEST(IdaGgl, KnifeEdgeMatchesTheClosedForm) {
  const std::string path = test::fresh_dir("ida-knife-edge") + "/ref_knife_edge.csv";
  {
    std::ofstream out(path);
    out << "t,x,y,theta\n";
    const double w = 2.0, c = 2.899053227347741 / (2 * w * w);
    for (int k = 0; k <= 1000; ++k) {
      const double t = 0.01 * k, s = std::sin(w * t), co = std::cos(w * t);
      char row[160];
      std::snprintf(row, sizeof row, "%.17g,%.17g,%.17g,%.17g\n", t, c * s * s, c * (w * t - s * co), w * t);
      out << row;
    }
  }
  const scene_model::LoadedScene knife = scene("knife_edge");
  const Result loose = run_ida_ggl(knife, 1e-6, std::nullopt, path);
  ASSERT_EQ(loose.status, "ok");
  ASSERT_TRUE(loose.trajectory_error_max.has_value());
  EXPECT_LE(*loose.trajectory_error_max, 3e-4);
  const Result tight = run_ida_ggl(knife, 1e-12, std::nullopt, path);
  ASSERT_EQ(tight.status, "ok");
  ASSERT_TRUE(tight.trajectory_error_max.has_value());
  EXPECT_LE(*tight.trajectory_error_max, 2e-9);
}

// Issue 10's range: every decade from 1e-3 to 1e-12 on the five scenes ends ok, with max |Phi| at the
// outputs at the tolerance's level. Measured max |Phi| / rtol over these 50 runs: at most 7.3 (the knife
// edge at 1e-4, a velocity-level row only; the rows are in m^2, m, m/s and rad, each of order one here),
// bound 70.
class Tolerances : public ::testing::TestWithParam<const char*> {};

TEST_P(Tolerances, EveryDecadeFrom1e3To1e12RunsToTheEnd) {
  const scene_model::LoadedScene loaded = scene(GetParam());
  for (int decade = 3; decade <= 12; ++decade) {
    const double rtol = std::pow(10.0, -decade);
    const Result r = run_ida_ggl(loaded, rtol, std::nullopt, "");
    EXPECT_EQ(r.status, "ok") << "rtol " << rtol;
    EXPECT_GT(r.steps, 0) << "rtol " << rtol;
    EXPECT_LE(r.max_constraint_violation, 70 * rtol) << "rtol " << rtol;
  }
}

INSTANTIATE_TEST_SUITE_P(IdaGgl, Tolerances,
                         ::testing::Values("pendulum", "slider_crank", "knife_edge", "stiff_spring", "three_link_deploy_a"));

// The engine's lock times on the three-link deployment (variant A): the rows of trajectory.csv whose
// events column names an event.
std::vector<std::pair<std::string, double>> engine_events(const std::string& out, const std::vector<std::string>& names) {
  std::vector<std::pair<std::string, double>> events;
  std::ifstream in(out + "/trajectory.csv");
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    for (const auto& name : names) {
      if (line.find(name) != std::string::npos) events.emplace_back(name, std::strtod(line.c_str(), nullptr));
    }
  }
  return events;
}

// Three-link A: the peer fires the scene's three locks, in the engine's order, at the engine's times.
// The engine (h = 1e-4, eps = 1e-10, tol 1e-12, in-process) fires an event at the first committed step
// at or after the crossing; before the first lock both integrate the same smooth motion, so IDA's root
// lies within that step (IDA 0.367256 s, engine 0.3673 s). After a lock the two differ in the impact: the
// peer stops the joint at once (plastic, header), the engine's penalty law over the next steps, so the
// later locks agree to the size of that difference (measured 2.5e-4 and 3.2e-4 s; the engine's own lock
// times move by 1.5e-3 s between h = 1e-3 and 2.5e-5), bound 3e-3 s. IDA's roots themselves converge:
// 1e-9 against 1e-12 differ by at most 4e-9 s (bound 1e-7).
TEST(IdaGgl, ThreeLinkLocksFireAsInTheEngine) {
  const scene_model::LoadedScene loaded = scene("three_link_deploy_a");
  const Result r9 = run_ida_ggl(loaded, 1e-9, std::nullopt, "");
  const Result r12 = run_ida_ggl(loaded, 1e-12, std::nullopt, "");
  ASSERT_EQ(r9.status, "ok");
  ASSERT_EQ(r12.status, "ok");
  ASSERT_EQ(r9.events.size(), 3u);
  ASSERT_EQ(r12.events.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(r9.events[i].name, r12.events[i].name);
    EXPECT_NEAR(r9.events[i].t, r12.events[i].t, 1e-7) << r9.events[i].name;
  }

  coordinator::RunOptions options;
  options.scene = loaded;
  options.overrides.h = 1e-4;
  options.overrides.eps = 1e-10;
  options.overrides.tol = 1e-12;
  options.transport = "direct";
  options.out_dir = test::fresh_dir("ida-three-link-engine");
  options.plot = false;
  options.progress = false;
  coordinator::use_builtin_modules(options);
  const coordinator::Summary engine = coordinator::run(options);
  ASSERT_EQ(engine.status, "ok");
  std::vector<std::string> names;
  for (const auto& e : r12.events) names.push_back(e.name);
  const auto expected = engine_events(options.out_dir, names);
  ASSERT_EQ(expected.size(), r12.events.size());
  const double h = 1e-4;
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(r12.events[i].name, expected[i].first) << "event " << i;
  }
  EXPECT_GT(r12.events[0].t, expected[0].second - h - 1e-9) << expected[0].first;
  EXPECT_LE(r12.events[0].t, expected[0].second + 1e-9) << expected[0].first;
  for (std::size_t i = 1; i < expected.size(); ++i) {
    EXPECT_NEAR(r12.events[i].t, expected[i].second, 3e-3) << expected[i].first;
  }
}

// The trajectory it writes is a reference sweep can read (the format of tests/reference/): a row at t = 0
// and every 0.01 s, t then the coordinates then the velocities; read back as the reference of the same
// (deterministic) run, the error is that of printing 16 digits, |q| <= 1 here: at most 1e-15, bound 4e-15.
TEST(IdaGgl, WritesItsTrajectoryAsAReference) {
  const scene_model::LoadedScene loaded = scene("pendulum");
  const std::string path = test::fresh_dir("ida-trajectory") + "/ref_pendulum.csv";
  const Result written = run_ida_ggl(loaded, 1e-8, 0.5, "", path);
  ASSERT_EQ(written.status, "ok");
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "t,x,y,vx,vy");
  int rows = 0;
  while (std::getline(in, line)) ++rows;
  EXPECT_EQ(rows, 51);  // t = 0, 0.01, ..., 0.5
  const Result again = run_ida_ggl(loaded, 1e-8, 0.5, path);
  ASSERT_EQ(again.status, "ok");
  ASSERT_TRUE(again.trajectory_error_max.has_value()) << "the rows written were not matched";
  EXPECT_LE(*again.trajectory_error_max, 4e-15);
  EXPECT_EQ(again.steps, written.steps);
  EXPECT_GE(written.failed_steps, 0);
  EXPECT_LT(written.failed_steps, written.steps);
}

// Dependent rows make the GGL iteration matrix singular: pendulum_redundant (the rod twice, rank 1 of 2)
// is refused before IDA starts, saying so, rather than failing with IDA_CONV_FAIL (as it did before).
TEST(IdaGgl, RefusesDependentRows) {
  const Result r = run_ida_ggl(scene("pendulum_redundant"), 1e-6, std::nullopt, "");
  EXPECT_EQ(r.status.rfind("refused: the 2 active rows have rank 1 at t = 0", 0), 0u) << r.status;
  EXPECT_EQ(r.steps, 0);
}

TEST(IdaGgl, RefusesAToleranceThatIsNotPositive) {
  const scene_model::LoadedScene loaded = scene("pendulum");
  EXPECT_THROW(run_ida_ggl(loaded, 0.0, 0.1, ""), std::invalid_argument);
  EXPECT_THROW(run_ida_ggl(loaded, -1e-6, 0.1, ""), std::invalid_argument);
  EXPECT_THROW(run_ida_ggl(loaded, std::nan(""), 0.1, ""), std::invalid_argument);
}

}  // namespace
}  // namespace stagger::ida_peer
