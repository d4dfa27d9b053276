// The constraint solvers side by side on the paper's scenes (METHOD.md T6, T9, T13-T16, T19 and
// R1-R8), each through the real coordinator and module processes over ipc. The figures quoted in
// the comments as "there" are METHOD.md's independent implementation.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <fstream>
#include <set>
#include <sstream>

#include "test_support.hpp"

namespace stagger::test {
namespace {

struct Outputs {
  int exit_code;
  std::string log;
  Summary summary;
  Csv trajectory;
};

Outputs run(const std::string& name, const std::string& args) {
  const std::string out = fresh_dir(name);
  const CommandResult r = run_coordinator(args, out);
  return Outputs{r.exit_code, r.output, Summary(out + "/summary.json"), Csv(out + "/trajectory.csv")};
}

Outputs run_ok(const std::string& name, const std::string& args) {
  Outputs o = run(name, args);
  EXPECT_EQ(o.exit_code, 0) << o.log;
  EXPECT_EQ(o.summary.text("status"), "ok") << o.log;
  return o;
}

double column_max_abs(const Csv& c, const std::string& name) {
  double worst = 0.0;
  for (std::size_t i = 0; i < c.rows(); ++i) worst = std::max(worst, std::abs(c.at(i, name)));
  return worst;
}

const std::string kPendulum = "--scene " + source_path("scenes/pendulum.pbtxt") +
                              " --reference " + source_path("tests/reference/ref_pendulum.csv");
const std::string kRedundant = "--scene " + source_path("scenes/pendulum_redundant.pbtxt");
const std::string kCrank = "--scene " + source_path("scenes/slider_crank.pbtxt") +
                           " --reference " + source_path("tests/reference/ref_slider_crank.csv");
const std::string kThreeLinkA = "--scene " + source_path("scenes/three_link_deploy_a.pbtxt");
const std::string kThreeLinkB = "--scene " + source_path("scenes/three_link_deploy_b.pbtxt");
// T14-T16, R7, R8: h = 0.01, tol 1e-4, fixed point at most 30 passes, 2 s (all locks engaged by 1.3 s).
const std::string kThreeLinkSettings = " --step 0.01 --end-time 2 --tol 1e-4 --max-passes 30";

// T6: pendulum, fixed point to 1e-6, h = 0.01: staggered (eps = 1e-6) needs fewer passes than
// Baumgarte Eq. (19) (gamma = 10): staggered mean <= 2.6 and < Baumgarte's; Baumgarte <= 4 and
// max |Phi| <= 1.2e-4 (there: 2.19 against 3.18; 6.6e-5).
TEST(Solvers, T6_StaggeredNeedsFewerPassesThanBaumgarte) {
  const std::string base = kPendulum + " --step 0.01 --tol 1e-6 --max-passes 30";
  const Outputs staggered = run_ok("t6s", base + " --constraint-solver staggered --eps 1e-6");
  const Outputs baumgarte = run_ok("t6b", base + " --constraint-solver baumgarte --gamma 10");
  EXPECT_LE(staggered.summary.number("passes_mean"), 2.6);
  EXPECT_LT(staggered.summary.number("passes_mean"), baumgarte.summary.number("passes_mean"));
  EXPECT_LE(baumgarte.summary.number("passes_mean"), 4.0);
  EXPECT_LE(baumgarte.summary.number("max_constraint_violation"), 1.2e-4);
}

// T9: crank, Baumgarte second order alpha = beta = 30, one pass: max |Phi| <= 1e-3 and worse than
// the staggered one-pass run of T7 (there: 4.8e-4 against 1.03e-4).
TEST(Solvers, T9_CrankBaumgarteSecondOrderOnePass) {
  const std::string base = kCrank + " --step 0.01 --end-time 0.82 --max-passes 1";
  const Outputs b2 = run_ok("t9b", base + " --constraint-solver baumgarte2 --alpha 30 --beta 30");
  const Outputs st = run_ok("t9s", base + " --constraint-solver staggered --eps 1e-6");
  EXPECT_LE(b2.summary.number("max_constraint_violation"), 1e-3);
  EXPECT_GT(b2.summary.number("max_constraint_violation"), st.summary.number("max_constraint_violation"));
}

// T13: the duplicated row. Staggered solves with plain Cholesky and splits lambda equally: runs to
// 10 s, max |lambda_k| <= 0.55 x the single-row value, max |Phi| <= 1e-3 (there: 5.2e-4; 7.36 against
// 14.7). Baumgarte with plain Cholesky fails at the first step and names the dependent rows.
TEST(Solvers, T13_DuplicatedRowSplitsLambda) {
  const std::string settings = " --eps 1e-6 --step 0.01 --tol 1e-10 --max-passes 30";
  const Outputs single = run_ok("t13a", kPendulum + settings);
  const Outputs twice = run_ok("t13b", kRedundant + settings);
  EXPECT_EQ(twice.summary.number("steps"), 1000.0);
  const double single_max = column_max_abs(single.trajectory, "lambda_rod");
  EXPECT_NEAR(single_max, 14.7, 0.1);
  for (const char* row : {"lambda_rod", "lambda_rod_again"}) {
    EXPECT_LE(column_max_abs(twice.trajectory, row), 0.55 * single_max) << row;
  }
  EXPECT_LE(twice.summary.number("max_constraint_violation"), 1e-3);

  const Outputs baumgarte = run("t13c", kRedundant + " --constraint-solver baumgarte --step 0.01 --max-passes 30");
  EXPECT_NE(baumgarte.exit_code, 0);
  EXPECT_EQ(baumgarte.summary.number("steps"), 0.0);
  const std::string status = baumgarte.summary.text("status");
  EXPECT_NE(status.find("solver_failed"), std::string::npos) << status;
  EXPECT_NE(status.find("'rod' 'rod_again'"), std::string::npos) << status;
  EXPECT_NE(status.find("step 1,"), std::string::npos) << status;
}

// T14: three-link variant B (distance locks: S singular when straight), staggered eps = 1e-6:
// every step converges; mean passes <= 3.5, max <= 8; wall pin |Phi| <= 5e-3 (there: 2.24, 4, 2.5e-3).
TEST(Solvers, T14_ThreeLinkDistanceLocksStaggered) {
  const Outputs o = run_ok("t14", kThreeLinkB + kThreeLinkSettings + " --constraint-solver staggered --eps 1e-6");
  EXPECT_EQ(o.summary.number("nonconverged_steps"), 0.0);
  EXPECT_LE(o.summary.number("passes_mean"), 3.5);
  EXPECT_LE(o.summary.number("passes_max"), 8.0);
  EXPECT_LE(std::max(column_max_abs(o.trajectory, "phi_wall_pin.1"), column_max_abs(o.trajectory, "phi_wall_pin.2")), 5e-3);
  EXPECT_GT(o.summary.number("max_cond_s"), 1e8);  // the singularity is there, and staggered rides it out
}

// T15 (negative): the same with Baumgarte Eq. (19), gamma = 10: at least one non-converged step,
// or cond(S) > 1e8 reported (there: 42 non-converged).
TEST(Solvers, T15_ThreeLinkDistanceLocksBaumgarteStruggles) {
  const Outputs o = run("t15", kThreeLinkB + kThreeLinkSettings + " --constraint-solver baumgarte --gamma 10");
  EXPECT_TRUE(o.summary.number("nonconverged_steps") >= 1.0 || o.summary.number("max_cond_s") > 1e8)
      << "non-converged " << o.summary.number("nonconverged_steps") << ", cond " << o.summary.number("max_cond_s");
  EXPECT_GE(o.summary.number("nonconverged_steps"), 1.0);
}

// The lock times of a three-link run, from the events column of trajectory.csv.
std::map<std::string, double> lock_times(const std::string& out) {
  std::map<std::string, double> times;
  std::ifstream in(out + "/trajectory.csv");
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    for (const char* name : {"wall_straight", "joint_12_straight", "joint_23_straight"}) {
      if (line.find(name) != std::string::npos) times[name] = std::strtod(line.c_str(), nullptr);
    }
  }
  return times;
}

// T16: three-link variant A (angle locks): cond(S) <= 1e3; lock times 0.37 / 0.73 / 1.20 s (+- 0.02);
// mean passes <= 3 (there: 668; 0.37 / 0.73 / 1.20; 1.88). The rows grow 6 -> 9.
TEST(Solvers, T16_ThreeLinkAngleLocks) {
  const std::string out = fresh_dir("t16");
  const CommandResult r = run_coordinator(kThreeLinkA + kThreeLinkSettings + " --constraint-solver staggered --eps 1e-6", out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_LE(s.number("max_cond_s"), 1e3);
  EXPECT_LE(s.number("passes_mean"), 3.0);
  const auto times = lock_times(out);
  ASSERT_EQ(times.size(), 3u);
  EXPECT_NEAR(times.at("joint_23_straight"), 0.37, 0.02);
  EXPECT_NEAR(times.at("joint_12_straight"), 0.73, 0.02);
  EXPECT_NEAR(times.at("wall_straight"), 1.20, 0.02);
  const Csv c(out + "/trajectory.csv");
  EXPECT_EQ(c.at(0, "active_rows"), 6.0);
  EXPECT_EQ(c.at(c.rows() - 1, "active_rows"), 9.0);
}

// Events change only the constraint module's rows: the dynamics module's requests and replies keep
// their sizes through every lock (it never re-handshakes), while the constraint module's lambda
// grows by one row (8 bytes) per lock.
TEST(Solvers, EventsLeaveTheDynamicsModuleUntouched) {
  const std::string out = fresh_dir("events");
  // Through the coordinator (--pass-link off), so that the trace sees every dynamics message.
  const CommandResult r =
      run_coordinator(kThreeLinkA + kThreeLinkSettings + " --pass-link off --trace " + out + "/trace.csv", out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Csv trace(out + "/trace.csv");  // module,step,request,request_bytes,reply,reply_bytes (strings read as 0)
  std::ifstream in(out + "/trace.csv");
  std::string line;
  std::getline(in, line);
  std::set<std::size_t> apply_sizes, point_sizes, force_sizes;
  int hellos = 0;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) cells.push_back(cell);
    ASSERT_EQ(cells.size(), 6u) << line;
    if (cells[2] == "hello") ++hellos;
    if (cells[0] == "dynamics" && cells[2] == "apply") apply_sizes.insert(std::stoul(cells[3]));
    if (cells[0] == "dynamics" && cells[4] == "point") point_sizes.insert(std::stoul(cells[5]));
    if (cells[0] == "constraint" && cells[4] == "force") force_sizes.insert(std::stoul(cells[5]));
  }
  EXPECT_EQ(hellos, 2);  // one handshake per module, none after a lock
  EXPECT_EQ(apply_sizes.size(), 1u);
  EXPECT_EQ(point_sizes.size(), 1u);
  ASSERT_EQ(force_sizes.size(), 4u);  // 6, 7, 8, 9 rows
  EXPECT_EQ(*force_sizes.rbegin() - *force_sizes.begin(), 3u * 8u);
}

// T19: the position-consistent scheme is a penalty method and inherits its limit: eps = 1e-6 at
// h = 0.01 is stable, eps = 1e-8 is flagged unstable (it stops, saying so) rather than running on.
TEST(Solvers, T19_PositionConsistentStabilityBoundary) {
  const std::string base = kPendulum + " --constraint-solver staggered-position --step 0.01 --max-passes 1";
  const Outputs stable = run_ok("t19a", base + " --eps 1e-6");
  EXPECT_LE(stable.summary.number("max_constraint_violation"), 3e-5);  // there: 1.5e-5
  const Outputs unstable = run("t19b", base + " --eps 1e-8");
  EXPECT_NE(unstable.exit_code, 0);
  EXPECT_NE(unstable.summary.text("status").find("diverged (unstable)"), std::string::npos) << unstable.summary.text("status");
  EXPECT_LT(unstable.summary.number("steps"), 1000.0);
  // Every step it did commit is in the trajectory.
  EXPECT_EQ(static_cast<double>(unstable.trajectory.rows()), unstable.summary.number("steps") + 1);
}

// ---- staggered-projected, METHOD.md section 5 ----

const std::string kProjected = " --constraint-solver staggered-projected --tol 1e-10 --max-passes 30";

// R1-R4 on the pendulum: Phi <= 2e-12 (h = 0.01 and 0.001); projections mean <= 2.5, max 3; passes as
// the literal scheme's; trajectory error <= 2e-2 / 2.6e-4; energy drift (10 s) <= 1.4e-2 / 2e-4
// (there: 1.0e-12; 1.8-1.9 (1.0 at h = 1e-3); 9.1e-3, 1.27e-4; 7.0e-3, 8.7e-5).
TEST(Solvers, R1to4_ProjectedPendulum) {
  const Outputs coarse = run_ok("r1p", kPendulum + kProjected + " --eps 1e-8 --step 0.01");
  const Outputs fine = run_ok("r1pf", kPendulum + kProjected + " --eps 1e-8 --step 0.001 --output-interval 0.01");
  const Outputs literal = run_ok("r1pl", kPendulum + " --constraint-solver staggered --tol 1e-10 --max-passes 30 --eps 1e-8 --step 0.01");
  for (const Outputs* o : {&coarse, &fine}) {
    EXPECT_LE(o->summary.number("max_constraint_violation"), 2e-12);
    EXPECT_LE(o->summary.number("projection_iterations_mean"), 2.5);
    EXPECT_LE(o->summary.number("projection_iterations_max"), 3.0);
  }
  EXPECT_NEAR(coarse.summary.number("passes_mean"), literal.summary.number("passes_mean"), 0.05);
  EXPECT_LE(coarse.summary.number("trajectory_error_max"), 2e-2);
  EXPECT_LE(fine.summary.number("trajectory_error_max"), 2.6e-4);
  EXPECT_LE(coarse.summary.number("max_energy_drift"), 1.4e-2);
  EXPECT_LE(fine.summary.number("max_energy_drift"), 2e-4);
  // eps = 0 works where the rows are independent.
  const Outputs zero = run_ok("r1p0", kPendulum + kProjected + " --eps 0 --step 0.01");
  EXPECT_LE(zero.summary.number("max_constraint_violation"), 2e-12);
}

// R4, long horizon: pendulum 100 s, h = 0.01: max |E - E0| <= 2e-2 (there: 9.1e-3).
TEST(Solvers, R4_ProjectedPendulumHundredSeconds) {
  const Outputs o = run_ok("r4", kPendulum + kProjected + " --eps 1e-8 --step 0.01 --end-time 100 --output-interval 0.1");
  EXPECT_LE(o.summary.number("max_energy_drift"), 2e-2);
  EXPECT_LE(o.summary.number("max_constraint_violation"), 2e-12);
}

// R1, R3 on the crank: Phi <= 2e-12; trajectory error <= 0.4 (h = 0.01) and <= 2.6e-3 (h = 0.001)
// (there: 0.196, 1.30e-3).
TEST(Solvers, R1R3_ProjectedCrank) {
  const Outputs coarse = run_ok("r3c", kCrank + kProjected + " --eps 1e-8 --step 0.01");
  const Outputs fine = run_ok("r3cf", kCrank + kProjected + " --eps 1e-8 --step 0.001 --output-interval 0.01");
  EXPECT_LE(coarse.summary.number("max_constraint_violation"), 2e-12);
  EXPECT_LE(fine.summary.number("max_constraint_violation"), 2e-12);
  EXPECT_LE(coarse.summary.number("trajectory_error_max"), 0.4);
  EXPECT_LE(fine.summary.number("trajectory_error_max"), 2.6e-3);
}

// R5: crank, one pass, eps = 1e-8: no phase loss, trajectory error <= 0.4; the literal scheme loses
// the phase (there: 0.196 against 43), and is not silent about it: its constraint rate rings from step
// to step (the velocity-level check, docs/method.md 5.13; measured: 0.0114 at t = 4.34 s, max |v| 11.3,
// while max |Phi| stays 4.6e-4), so it ends ok_with_warnings (exit 3) where the projected one says ok.
TEST(Solvers, R5_ProjectedCrankOnePassKeepsPhase) {
  const std::string base = kCrank + " --eps 1e-8 --step 0.01 --max-passes 1";
  const Outputs projected = run_ok("r5p", base + " --constraint-solver staggered-projected");
  const Outputs literal = run("r5l", base + " --constraint-solver staggered");
  EXPECT_LE(projected.summary.number("trajectory_error_max"), 0.4);
  EXPECT_GT(literal.summary.number("trajectory_error_max"), 10.0);
  EXPECT_EQ(literal.exit_code, 3) << literal.log;
  const std::string status = literal.summary.text("status");
  EXPECT_EQ(status.rfind("ok_with_warnings: the velocity-level constraint violation", 0), 0u) << status;
  EXPECT_GT(literal.summary.number("first_velocity_warning_step"), 0.0);
  EXPECT_LT(literal.summary.number("first_velocity_warning_step"), 1000.0);  // within 10 s of 1000 steps
  EXPECT_EQ(projected.summary.number("first_velocity_warning_step"), 0.0);
  EXPECT_LE(projected.summary.number("max_velocity_violation"), 1e-3 * projected.summary.number("velocity_scale"));
}

// R6: duplicated row, eps = 1e-6 and 1e-8: plain Cholesky, lambda_k <= 0.55 x 14.7, Phi <= 2e-12;
// eps = 0 with dependent rows is refused with a clear error.
TEST(Solvers, R6_ProjectedDuplicatedRow) {
  for (const char* eps : {"1e-6", "1e-8"}) {
    const Outputs o = run_ok(std::string("r6-") + eps, kRedundant + kProjected + " --step 0.01 --eps " + eps);
    EXPECT_LE(o.summary.number("max_constraint_violation"), 2e-12) << eps;
    for (const char* row : {"lambda_rod", "lambda_rod_again"}) {
      EXPECT_LE(column_max_abs(o.trajectory, row), 0.55 * 14.7) << eps << " " << row;
    }
  }
  const Outputs zero = run("r6-0", kRedundant + kProjected + " --step 0.01 --eps 0");
  EXPECT_NE(zero.exit_code, 0);
  EXPECT_NE(zero.summary.text("status").find("plain Cholesky"), std::string::npos) << zero.summary.text("status");
}

// R7: three-link B, eps = 1e-6 and 1e-8: every step converges within 30 passes; mean <= 4, max <= 6;
// Phi <= 5e-5 (there: 0 non-converged; 1.95 (3); 2.3e-5).
// R8: three-link A: Phi <= 2e-12, every step converged, mean passes <= 3 (there: 9.9e-13; 1.84-1.92).
TEST(Solvers, R7R8_ProjectedThreeLink) {
  for (const char* eps : {"1e-6", "1e-8"}) {
    const Outputs b = run_ok(std::string("r7-") + eps, kThreeLinkB + kThreeLinkSettings +
                                                           " --constraint-solver staggered-projected --eps " + eps);
    EXPECT_EQ(b.summary.number("nonconverged_steps"), 0.0) << eps;
    EXPECT_LE(b.summary.number("passes_mean"), 4.0) << eps;
    EXPECT_LE(b.summary.number("passes_max"), 6.0) << eps;
    EXPECT_LE(b.summary.number("max_constraint_violation"), 5e-5) << eps;
    const Outputs a = run_ok(std::string("r8-") + eps, kThreeLinkA + kThreeLinkSettings +
                                                           " --constraint-solver staggered-projected --eps " + eps);
    EXPECT_LE(a.summary.number("max_constraint_violation"), 2e-12) << eps;
    EXPECT_EQ(a.summary.number("nonconverged_steps"), 0.0) << eps;
    EXPECT_LE(a.summary.number("passes_mean"), 3.0) << eps;
  }
}

// Penalty and augmented Lagrangian (beyond the figures of METHOD.md): the augmented multiplier
// update drives Phi to the pass tolerance where plain penalty leaves Phi = eps lambda. Over 2 s
// (measured: AL 9e-10 and trajectory error 2.3e-3, penalty 1.5e-2 and 3.5e-2). Converged, AL is the
// trapezoidal rule on the index-3 system, whose multiplier oscillation grows: past about 5 s it
// diverges (docs/limits.md), so the test stays at 2 s.
TEST(Solvers, AugmentedLagrangianBeatsPenalty) {
  const std::string base = kPendulum + " --step 0.01 --eps 1e-3 --tol 1e-10 --max-passes 200 --end-time 2";
  const Outputs penalty = run_ok("pen", base + " --constraint-solver penalty");
  const Outputs al = run_ok("al", base + " --constraint-solver augmented-lagrangian");
  // Penalty: |Phi| ~ eps |lambda| with lambda up to 14.7 N/m: about 1.5e-2.
  EXPECT_GT(penalty.summary.number("max_constraint_violation"), 5e-3);
  EXPECT_LE(al.summary.number("max_constraint_violation"), 1e-3);
  EXPECT_LT(al.summary.number("trajectory_error_max"), penalty.summary.number("trajectory_error_max"));
}

}  // namespace
}  // namespace stagger::test

namespace stagger::test {
namespace {

// T11: the fixed-point iteration between the modules and Newton on the coupled system converge to
// the same discrete solution (pendulum and crank, tol 1e-10): max |Phi| equal within 1% (there:
// within 0.1%). Newton needs about 2-3 iterations where fixed point needs 3-4 passes.
TEST(Solvers, T11_FixedPointAndNewtonAgree) {
  for (const std::string& scene : {kPendulum, kCrank}) {
    const std::string base = scene + " --eps 1e-8 --step 0.01 --end-time 5 --tol 1e-10 --max-passes 30";
    const Outputs fp = run_ok("t11fp", base + " --iteration fixed-point");
    const Outputs newton = run_ok("t11n", base + " --iteration newton");
    const double a = fp.summary.number("max_constraint_violation"), b = newton.summary.number("max_constraint_violation");
    EXPECT_NEAR(b, a, 0.01 * a) << scene;
    EXPECT_NEAR(newton.summary.number("trajectory_error_max"), fp.summary.number("trajectory_error_max"),
                1e-6 + 0.01 * fp.summary.number("trajectory_error_max"));
    EXPECT_LE(newton.summary.number("passes_mean"), 3.5) << scene;
    EXPECT_EQ(newton.summary.text("iteration"), "newton");
    EXPECT_EQ(newton.summary.number("nonconverged_steps"), 0.0);
  }
}

}  // namespace
}  // namespace stagger::test
