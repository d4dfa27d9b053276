// Issue 13 (planar): scenes/axle_moving_track.pbtxt (a ground point on a prescribed path, a point on a line
// fixed in another body, a driven angle asin(0.1 sin 10t)) through the real coordinator and its two module
// processes, against an independent high-accuracy reference, and a scene-file error that names file:line.
//
// Reference: the same model (its M, Q, Phi, B, dPhi/dt, g, each checked against finite differences and closed
// forms in tests/unit/core/model_test.cpp) integrated here as the index-1 ODE a = M^-1 (Q - B^T lambda),
// S lambda = B M^-1 Q + g (scene_model::consistent_initial_state at every stage) by classical RK4 at 1e-4 s:
// another integrator and another treatment of the constraints (no multiplier dynamics, no eps, no passes).
// Its own error is estimated against RK4 at 2e-4 s (Richardson: e(1e-4) ~ |y(2e-4) - y(1e-4)| / 15).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <regex>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/model.hpp"
#include "test_support.hpp"

namespace stagger::test {
namespace {

using Eigen::VectorXd;

constexpr double kEndTime = 2.0;    // the scene's
constexpr double kInterval = 0.01;  // the scene's output interval
const char* const kScene = "scenes/axle_moving_track.pbtxt";
const char* const kReferenceCsv = "tests/reference/ref_axle_moving_track.csv";  // this file's RK4 reference, written out

struct Reference {
  std::vector<VectorXd> q, v;  // at k * kInterval, k = 0 .. kEndTime / kInterval
  double max_abs_phi = 0.0;
};

// RK4 on (q, v)' = (v, a(q, v, t)), the index-1 acceleration of the model; steps per output interval given.
Reference rk4_reference(const scene_model::Model& model, int steps_per_interval) {
  const double h = kInterval / steps_per_interval;
  const int n = model.n();
  auto f = [&](const VectorXd& y, double t) {
    VectorXd dy(2 * n);
    dy.head(n) = y.tail(n);
    dy.tail(n) = scene_model::consistent_initial_state(model, y.head(n), y.tail(n), t).a;
    return dy;
  };
  VectorXd y(2 * n);
  y << model.initial_q(), model.initial_v();
  Reference ref;
  ref.q.push_back(y.head(n));
  ref.v.push_back(y.tail(n));
  const auto intervals = static_cast<int>(std::lround(kEndTime / kInterval));
  for (int k = 0; k < intervals; ++k) {
    for (int j = 0; j < steps_per_interval; ++j) {
      const double t = (static_cast<double>(k) * steps_per_interval + j) * h;  // from the integer step, never t += h
      const VectorXd k1 = f(y, t), k2 = f(y + 0.5 * h * k1, t + 0.5 * h), k3 = f(y + 0.5 * h * k2, t + 0.5 * h);
      const VectorXd k4 = f(y + h * k3, t + h);
      y += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    ref.q.push_back(y.head(n));
    ref.v.push_back(y.tail(n));
    const double t = (k + 1) * kInterval;
    ref.max_abs_phi = std::max(ref.max_abs_phi, model.phi(y.head(n), y.tail(n), t).cwiseAbs().maxCoeff());
  }
  return ref;
}

const scene_model::Model& model() {
  static const scene_model::Model m(scene_model::load_scene_file(source_path(kScene)).description());
  return m;
}

const Reference& reference() {
  static const Reference r = rk4_reference(model(), 100);  // h = 1e-4 s
  return r;
}

struct AxleRun {
  std::string status;
  double max_violation = 0.0;
  double nonconverged = -1.0;
  double max_error = 0.0;  // over every row at an output time and every coordinate (m or rad)
  double coordinator_error = -1.0;  // summary.json's trajectory_error_max against the shipped reference CSV
  std::size_t rows = 0;
  std::string output;
};

AxleRun run_scene(const std::string& name, const std::string& args) {
  const std::string out = fresh_dir(name);
  const CommandResult r = run_coordinator(
      "--no-report --scene " + source_path(kScene) + " --reference " + source_path(kReferenceCsv) + " " + args, out);
  AxleRun run;
  run.output = r.output;
  EXPECT_EQ(r.exit_code, 0) << r.output;
  const Summary s(out + "/summary.json");
  run.status = s.text("status");
  run.max_violation = s.number("max_constraint_violation");
  run.nonconverged = s.number("nonconverged_steps");
  run.coordinator_error = s.number("trajectory_error_max");
  const Csv c(out + "/trajectory.csv");
  run.rows = c.rows();
  const std::vector<std::string>& names = model().coordinate_names();
  for (std::size_t row = 0; row < c.rows(); ++row) {
    const double t = c.at(row, "t");
    const auto k = static_cast<std::size_t>(std::llround(t / kInterval));
    if (std::abs(t - static_cast<double>(k) * kInterval) > 1e-9 || k >= reference().q.size()) continue;
    for (std::size_t j = 0; j < names.size(); ++j) {
      run.max_error = std::max(run.max_error, std::abs(c.at(row, names[j]) - reference().q[k][static_cast<Eigen::Index>(j)]));
    }
  }
  return run;
}

TEST(AxleMovingTrack, TheReferenceIsFarMoreAccurateThanTheRunsItJudges) {
  // Reference: RK4 at 2e-4 s; its difference to 1e-4 s is 15x RK4's error at 1e-4 s (order 4). The bound, 1e-9,
  // is 1e-3 of the staggered runs' error below (~1e-6; measured here 2e-15), so it cannot mask theirs;
  // the index-1 ODE drifts off Phi = 0 only by its integration error, which the second check bounds alike.
  const Reference coarse = rk4_reference(model(), 50);
  double diff = 0.0;
  for (std::size_t k = 0; k < coarse.q.size(); ++k) diff = std::max(diff, (coarse.q[k] - reference().q[k]).cwiseAbs().maxCoeff());
  EXPECT_LE(diff / 15.0, 1e-9) << "RK4 1e-4 vs 2e-4 s: " << diff;
  std::printf("[ measured ] reference error estimate %.3g, its max|Phi| %.3g\n", diff / 15.0, reference().max_abs_phi);
  EXPECT_LE(reference().max_abs_phi, 1e-9);
  // Not vacuous: the mechanism moves (the load swings and slides by centimetres).
  double travel = 0.0;
  for (const VectorXd& q : reference().q) travel = std::max(travel, (q - reference().q.front()).cwiseAbs().maxCoeff());
  EXPECT_GE(travel, 0.05) << "largest coordinate change over the run";
}

// The reference as tests/reference/ref_axle_moving_track.csv holds it: t, the coordinates, the velocities.
std::string reference_csv(const Reference& ref) {
  std::string out = "t";
  for (const std::string& name : model().coordinate_names()) out += "," + name;
  for (const std::string& name : model().velocity_names()) out += "," + name;
  out += "\n";
  char cell[32];
  for (std::size_t k = 0; k < ref.q.size(); ++k) {
    std::snprintf(cell, sizeof cell, "%.15e", static_cast<double>(k) * kInterval);
    out += cell;
    for (const VectorXd* x : {&ref.q[k], &ref.v[k]}) {
      for (Eigen::Index j = 0; j < x->size(); ++j) {
        std::snprintf(cell, sizeof cell, ",%.15e", (*x)[j]);
        out += cell;
      }
    }
    out += "\n";
  }
  return out;
}

TEST(AxleMovingTrack, ShippedReferenceCsvIsThisReference) {
  // Reference: this file's RK4 reference; the CSV holds it to 16 significant digits (%.15e), so every entry must
  // agree to 1e-14 relative (1e-12 absolute for the O(1) entries: rounding of the pass-free RK4 on another
  // compiler). Made by STAGGER_WRITE_REFERENCE=1 build/bin/integration_tests --gtest_filter='*ShippedReference*'
  // (tests/reference/README.md).
  const std::string text = reference_csv(reference());
  if (std::getenv("STAGGER_WRITE_REFERENCE") != nullptr) std::ofstream(source_path(kReferenceCsv)) << text;
  const Csv csv(source_path(kReferenceCsv));
  ASSERT_EQ(csv.rows(), reference().q.size());
  double worst = 0.0;
  for (std::size_t k = 0; k < csv.rows(); ++k) {
    EXPECT_NEAR(csv.at(k, "t"), static_cast<double>(k) * kInterval, 1e-15);
    for (std::size_t j = 0; j < model().coordinate_names().size(); ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      worst = std::max(worst, std::abs(csv.at(k, model().coordinate_names()[j]) - reference().q[k][i]));
      worst = std::max(worst, std::abs(csv.at(k, model().velocity_names()[j]) - reference().v[k][i]));
    }
  }
  EXPECT_LE(worst, 1e-12);
}

TEST(AxleMovingTrack, RunsOkNearTheReferenceAtSecondOrder) {
  // Runs: the scene's staggered method (eps 1e-9, tol 1e-11) at its h = 1e-3 s and at h/2, over ipc.
  // Status: "ok" with no step left unconverged (2 passes per step were measured).
  // Constraint violation: the trapezoid keeps B v + dPhi/dt = 0 and lets Phi drift by O(h^2) on the driven rows
  // (the driver's f'' = up to 10 rad/s^2; measured 8.4e-7 rad at 1e-3 s, 2.1e-7 at h/2); the bound h^2 |f''|max / 4
  // = 2.5e-6 at 1e-3 s is 3x the measurement and must fall as h^2.
  // Error: the largest difference of any coordinate at any output time to the reference. The method is second
  // order, so e(h) / e(h/2) must be about 4 (log2 within 2 +- 0.3, the STYLE.md order test). Measured e = 1.9e-6 m
  // at 1e-3 s and 5.1e-7 at h/2 (e = C h^2, C = 1.9 m/s^2); the bound 1e-5 leaves 5x for another compiler's
  // rounding of the pass loop. A wrong element is far outside it: without the track's p_tt in g the run and
  // the reference part by 0.36 m within 2 s (tried).
  const AxleRun coarse = run_scene("axle_h", "");
  const AxleRun fine = run_scene("axle_h2", "--step 0.0005");
  for (const AxleRun* r : {&coarse, &fine}) {
    EXPECT_EQ(r->status, "ok") << r->output;
    EXPECT_EQ(r->nonconverged, 0.0);
    EXPECT_EQ(r->rows, static_cast<std::size_t>(std::lround(kEndTime / kInterval)) + 1);
  }
  EXPECT_LE(coarse.max_violation, 2.5e-6);
  EXPECT_LE(fine.max_violation, 2.5e-6 / 4.0 * 1.2);
  EXPECT_LE(coarse.max_error, 1e-5);
  // The coordinator's own measure against the shipped CSV (max abs q error at its times) is the same number.
  EXPECT_NEAR(coarse.coordinator_error, coarse.max_error, 1e-12);
  const double order = std::log2(coarse.max_error / fine.max_error);
  EXPECT_NEAR(order, 2.0, 0.3) << "e(h) = " << coarse.max_error << " e(h/2) = " << fine.max_error;
  std::printf("[ measured ] max|Phi| %.3g / %.3g; error against the reference %.3g / %.3g (h = 1e-3 / 5e-4 s)\n",
              coarse.max_violation, fine.max_violation, coarse.max_error, fine.max_error);
}

TEST(AxleMovingTrack, ProjectedRunHoldsTheRowsAndTheReference) {
  // staggered-projected projects q and v onto Phi = 0 and B v + dPhi/dt = 0 after each step (docs/method.md 5.8),
  // the rheonomic rows at their t: max|Phi| at rounding level (measured 3.7e-15; the bound 1e-12 is 1e4 ulps of
  // the O(1) m coordinates), and the same error bound as the plain run (the projection moves q by O(h^2) only).
  const AxleRun r = run_scene("axle_projected", "--constraint-solver staggered-projected");
  EXPECT_EQ(r.status, "ok") << r.output;
  EXPECT_LE(r.max_violation, 1e-12);
  EXPECT_LE(r.max_error, 1e-5);
}

TEST(AxleMovingTrack, AnExpressionErrorNamesFileLineAndColumn) {
  // Reference: the scene text with one misspelt function; the coordinator must stop before starting the modules
  // with bad_scene naming the file, the line of the field (counted in the text) and the column in the expression.
  std::string text = slurp(source_path(kScene));
  const std::string good = "expression: \"asin(0.1*sin(10*t))\"";
  const std::size_t at = text.find(good);
  ASSERT_NE(at, std::string::npos);
  text.replace(at, good.size(), "expression: \"asin(0.1*sni(10*t))\"");
  const int line = static_cast<int>(std::count(text.begin(), text.begin() + static_cast<long>(at), '\n')) + 1;
  const std::string dir = fresh_dir("axle_bad");
  const std::string file = dir + "/bad.pbtxt";
  std::ofstream(file) << text;
  const CommandResult r = run_coordinator("--scene " + file, dir + "/out");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find(file + ":" + std::to_string(line) + ":"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("constraints[2].driven_angle.expression: column 10: unknown function 'sni'"), std::string::npos)
      << r.output;
}

}  // namespace
}  // namespace stagger::test
