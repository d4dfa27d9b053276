// The acceptance figures of METHOD.md section 4 that the engine covers (T2-T5, T7, T8, T10,
// T12, T17, T18), each through the real coordinator and its two module processes over ipc.
// "measured here" values quoted in the comments are METHOD.md's independent implementation.
#include <gtest/gtest.h>

#include <cmath>

#include "test_support.hpp"

namespace stagger::test {
namespace {

struct Outputs {
  Summary summary;
  Csv trajectory;
};

Outputs run_ok(const std::string& name, const std::string& args) {
  const std::string out = fresh_dir(name);
  const CommandResult r = run_coordinator(args, out);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  Outputs run{Summary(out + "/summary.json"), Csv(out + "/trajectory.csv")};
  EXPECT_EQ(run.summary.text("status"), "ok") << r.output;
  return run;
}

const std::string kPendulum = "--scene " + source_path("scenes/pendulum.pbtxt") +
                              " --reference " + source_path("tests/reference/ref_pendulum.csv");
const std::string kCrank = "--scene " + source_path("scenes/slider_crank.pbtxt") +
                           " --reference " + source_path("tests/reference/ref_slider_crank.csv");

// T2: the discrete invariant of the converged staggered step for the pendulum (METHOD.md
// section 1): Phi^n - eps (lambda^n - lambda^0) + delta^2 (|v^n|^2 - |v^0|^2) = 0, to <= 1e-11
// at every step (measured there: <= 2.2e-14).
TEST(Acceptance, T2_PendulumDriftIdentity) {
  const double eps = 1e-8, h = 0.01, delta = h / 2;
  const Outputs run = run_ok("t2", kPendulum + " --eps 1e-8 --step 0.01 --tol 1e-12 --max-passes 50 --end-time 10");
  const Csv& c = run.trajectory;
  ASSERT_EQ(c.rows(), 1001u);
  const double lambda0 = c.at(0, "lambda_rod");
  const double v0 = std::hypot(c.at(0, "vx"), c.at(0, "vy"));
  double worst = 0.0;
  for (std::size_t i = 0; i < c.rows(); ++i) {
    const double v2 = c.at(i, "vx") * c.at(i, "vx") + c.at(i, "vy") * c.at(i, "vy");
    const double invariant = c.at(i, "phi_rod") - eps * (c.at(i, "lambda_rod") - lambda0) + delta * delta * (v2 - v0 * v0);
    worst = std::max(worst, std::abs(invariant));
  }
  EXPECT_LE(worst, 1e-11);
}

// T3: pendulum, staggered, eps = 1e-8, h = 0.01, FP tol 1e-10: max |Phi| in [4.85e-4, 4.95e-4]
// (= delta^2 2 g L = 4.905e-4), passes mean <= 4, max <= 5, trajectory error <= 1e-2
// (measured there: 4.90e-4; 3.40 (4); 5.7e-3).
TEST(Acceptance, T3_PendulumStaggeredConverged) {
  const Outputs run = run_ok("t3", kPendulum + " --constraint-solver staggered --eps 1e-8 --step 0.01 --tol 1e-10 --max-passes 30");
  const Summary& s = run.summary;
  EXPECT_GE(s.number("max_constraint_violation"), 4.85e-4);
  EXPECT_LE(s.number("max_constraint_violation"), 4.95e-4);
  EXPECT_LE(s.number("passes_mean"), 4.0);
  EXPECT_LE(s.number("passes_max"), 5.0);
  EXPECT_LE(s.number("trajectory_error_max"), 1e-2);
  EXPECT_EQ(s.number("nonconverged_steps"), 0.0);
}

// T4: as T3 with h = 0.001: max |Phi| <= 7e-6, trajectory error <= 1.5e-4 (there: 4.8e-6; 5.9e-5).
TEST(Acceptance, T4_PendulumStaggeredSmallStep) {
  const Outputs run = run_ok("t4", kPendulum + " --eps 1e-8 --step 0.001 --tol 1e-10 --max-passes 30 --output-interval 0.01");
  EXPECT_LE(run.summary.number("max_constraint_violation"), 7e-6);
  EXPECT_LE(run.summary.number("trajectory_error_max"), 1.5e-4);
}

// T5: pendulum, staggered eps = 1e-6, one pass (pred 1), h = 0.01: max |Phi| <= 2.5e-3,
// trajectory error <= 5e-3 (there: 1.41e-3; 2.0e-3).
TEST(Acceptance, T5_PendulumOnePass) {
  const Outputs run = run_ok("t5", kPendulum + " --eps 1e-6 --step 0.01 --max-passes 1 --predictor 1");
  EXPECT_LE(run.summary.number("max_constraint_violation"), 2.5e-3);
  EXPECT_LE(run.summary.number("trajectory_error_max"), 5e-3);
  EXPECT_EQ(run.summary.number("passes_max"), 1.0);
}

// T7: crank, h = 0.01, T = 0.82, staggered eps = 1e-6, one pass: max |Phi_1| <= 2e-4 (there: 1.03e-4).
TEST(Acceptance, T7_CrankStaggeredOnePass) {
  const Outputs run = run_ok("t7", kCrank + " --constraint-solver staggered --eps 1e-6 --step 0.01 --end-time 0.82 --max-passes 1");
  double phi1 = 0.0;
  for (std::size_t i = 0; i < run.trajectory.rows(); ++i) {
    phi1 = std::max(phi1, std::abs(run.trajectory.at(i, "phi_crank_pin.1")));
  }
  EXPECT_LE(phi1, 2e-4);
  EXPECT_LE(run.summary.number("max_constraint_violation"), 2e-4);  // the done criterion
  EXPECT_EQ(run.summary.number("steps"), 82.0);
}

// T8: crank, same, position-consistent eps = 1e-6, one pass and iterated: max |Phi| <= 2.5e-5
// (there: 1.27e-5).
TEST(Acceptance, T8_CrankPositionConsistent) {
  const std::string base = kCrank + " --constraint-solver staggered-position --eps 1e-6 --step 0.01 --end-time 0.82";
  const Outputs one = run_ok("t8a", base + " --max-passes 1");
  EXPECT_LE(one.summary.number("max_constraint_violation"), 2.5e-5);
  const Outputs iterated = run_ok("t8b", base + " --max-passes 30 --tol 1e-10");
  EXPECT_LE(iterated.summary.number("max_constraint_violation"), 2.5e-5);
  EXPECT_GT(iterated.summary.number("passes_mean"), 1.0);
}

// T10: crank, 10 s, h = 0.001, staggered eps = 1e-8 iterated: trajectory error <= 5e-4 and
// max |Phi| <= 1.5e-5 (there: 2.3e-4; 8.8e-6).
TEST(Acceptance, T10_CrankTenSeconds) {
  const Outputs run = run_ok("t10", kCrank + " --eps 1e-8 --step 0.001 --end-time 10 --tol 1e-10 --max-passes 30 --output-interval 0.01");
  EXPECT_LE(run.summary.number("trajectory_error_max"), 5e-4);
  EXPECT_LE(run.summary.number("max_constraint_violation"), 1.5e-5);
}

// T12: staggered with eps = 0 and 1e-16 equals eps = 1e-8 (pendulum, h = 0.01): max |Phi|
// within 1% (there: identical 4.90e-4).
TEST(Acceptance, T12_EpsZeroMatchesSmallEps) {
  const std::string base = kPendulum + " --step 0.01 --tol 1e-10 --max-passes 30";
  const double ref = run_ok("t12a", base + " --eps 1e-8").summary.number("max_constraint_violation");
  for (const char* eps : {"0", "1e-16"}) {
    const double got = run_ok(std::string("t12-") + eps, base + " --eps " + eps).summary.number("max_constraint_violation");
    EXPECT_NEAR(got, ref, 0.01 * ref) << "eps = " << eps;
  }
}

// T17: knife edge, h = 0.001, staggered nonholonomic eps = 1e-8, FP tol 1e-10: error against
// the analytic solution (METHOD.md 3b) <= 6e-5; |x| <= g sin(alpha)/(2 w^2) + 1e-4 (there: 2.7e-5).
TEST(Acceptance, T17_KnifeEdgeAnalytic) {
  const Outputs run = run_ok("t17", "--scene " + source_path("scenes/knife_edge.pbtxt") +
                                    " --eps 1e-8 --step 0.001 --tol 1e-10 --max-passes 30 --end-time 10 --output-interval 0.01");
  const double g_sin = 9.81 * std::sin(0.3), w = 2.0, c = g_sin / (2 * w * w);
  const Csv& k = run.trajectory;
  ASSERT_EQ(k.rows(), 1001u);
  double err = 0.0, x_max = 0.0;
  for (std::size_t i = 0; i < k.rows(); ++i) {
    const double t = k.at(i, "t");
    err = std::max({err, std::abs(k.at(i, "x") - c * std::pow(std::sin(w * t), 2)),
                    std::abs(k.at(i, "y") - c * (w * t - std::sin(w * t) * std::cos(w * t))),
                    std::abs(k.at(i, "theta") - w * t)});
    x_max = std::max(x_max, std::abs(k.at(i, "x")));
  }
  EXPECT_LE(err, 6e-5);
  EXPECT_LE(x_max, c + 1e-4);
  // The constraint force does no work: energy (gravity potential included) is conserved.
  EXPECT_LE(run.summary.number("max_energy_drift"), 1e-4);
}

// T18: pendulum 100 s, h = 0.01, staggered iterated: max |E - E0| <= 6e-3, max |Phi| <= 6e-4
// (there: 3.6e-3; 4.9e-4).
TEST(Acceptance, T18_PendulumLongHorizonEnergy) {
  const Outputs run = run_ok("t18", kPendulum + " --eps 1e-8 --step 0.01 --end-time 100 --tol 1e-10 --max-passes 30 --output-interval 0.1");
  EXPECT_LE(run.summary.number("max_energy_drift"), 6e-3);
  EXPECT_LE(run.summary.number("max_constraint_violation"), 6e-4);
  EXPECT_EQ(run.summary.number("steps"), 10000.0);
}

}  // namespace
}  // namespace stagger::test
