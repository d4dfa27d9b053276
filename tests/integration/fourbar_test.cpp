// Issue 10: the N four-bar mechanism (`fourbar:N`, IFToMM benchmark A02) through its singular
// positions, through the three real processes over ipc. Each run must EITHER follow the physical
// branch over the whole 10 s (every crank within a stated bound of the reference theta, every coupler
// horizontal within it, through about 10 singular positions) and say "ok", OR end with a status other
// than "ok" that says where (the step and t), the rows before that t still on the branch. A run that
// leaves the reference and says "ok" is the defect this file is about.
//
// Reference: tests/support/fourbar_reference.hpp, the branch reduced to theta'' = -kappa cos(theta)
// (from the mechanism's T and V; tests/unit/scene_io/fourbar_test.cpp checks it against the model),
// by RK4 at 1e-4 s (error ~1e-12 rad), sampled at the scene's output times (0.01 s).
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "fourbar_reference.hpp"
#include "test_support.hpp"

namespace stagger::test {
namespace {

namespace fb = fourbar;

constexpr double kEndTime = 10.0;   // the scene's (and the benchmark's) end
constexpr double kInterval = 0.01;  // the scene's output interval

// Fixed steps (the scene's h = 1e-3): a regular run (N = 1, where both cranks carry the same load)
// is 6.0e-5 rad off at worst, falling as h^2 (1.5e-5 at h/2), the trapezoid's error in the scene's
// Cartesian coordinates (on the reduced equation it is 7.0e-6). The bound is 16x that figure; a
// crank that follows the crossed branch, or a mechanism that no longer turns over, is off by O(1) rad.
constexpr double kFixedStepBound = 1e-3;  // rad

// Error control: the local error is measured per unit step relative to atol + rtol |q| (atol = rtol),
// with |theta| up to 31 rad here, so the global error goes as rtol (1 + |theta|); the bound is 100x
// that, as in ErrorControl.TheErrorFollowsTheTolerance (measured for N = 1: 2.0e-4 rad at rtol 1e-6).
double controlled_bound(int loops, double rtol) {
  return 100.0 * rtol * (1.0 + std::abs(fb::solve(loops, kEndTime, kEndTime, 1e-4).back().theta));
}

// What a run did, against the reference.
struct Outcome {
  int exit_code = -1;
  std::string status;
  double max_crank_error = 0.0;    // rad, over every row and crank
  double max_coupler_angle = 0.0;  // rad
  double first_beyond = -1.0;      // t of the first row beyond the bound (-1: none)
  double where = -1.0;             // t named by a status other than "ok" (-1: none)
  int engine_passes = 0;           // singular positions crossed by crank 0
  std::size_t rows = 0;
};

// "t = X s" in a status (the first one), or -1.
double time_named(const std::string& status) {
  const std::size_t at = status.find("t = ");
  return at == std::string::npos ? -1.0 : std::strtod(status.c_str() + at + 4, nullptr);
}

Outcome run_fourbar(const std::string& name, int loops, const std::string& args, double bound) {
  const std::string out = fresh_dir(name);
  const CommandResult r = run_coordinator("--scene fourbar:" + std::to_string(loops) + " " + args, out);
  Outcome o;
  o.exit_code = r.exit_code;
  const Summary s(out + "/summary.json");
  o.status = s.text("status");
  o.where = o.status == "ok" ? -1.0 : time_named(o.status);
  const std::vector<fb::BranchState> ref = fb::solve(loops, kEndTime, kInterval, 1e-4);
  const Csv c(out + "/trajectory.csv");
  o.rows = c.rows();
  for (std::size_t row = 0; row < c.rows(); ++row) {
    const double t = c.at(row, "t");
    const auto j = static_cast<std::size_t>(std::llround(t / kInterval));
    if (std::abs(t - static_cast<double>(j) * kInterval) > 1e-9 || j >= ref.size()) continue;  // not an output time
    double crank = 0.0, coupler = 0.0;  // this row's worst
    for (int i = 0; i <= loops; ++i) {
      crank = std::max(crank, std::abs(c.at(row, "crank" + std::to_string(i) + ".theta") - ref[j].theta));
    }
    for (int i = 1; i <= loops; ++i) coupler = std::max(coupler, std::abs(c.at(row, "coupler" + std::to_string(i) + ".theta")));
    o.max_crank_error = std::max(o.max_crank_error, crank);
    o.max_coupler_angle = std::max(o.max_coupler_angle, coupler);
    const double worst = std::max(crank, coupler);
    if (worst > bound && o.first_beyond < 0) o.first_beyond = t;
  }
  if (c.rows() > 0) {
    o.engine_passes = fb::singular_passes(fb::initial_state(), {c.at(c.rows() - 1, "crank0.theta"), 0.0});
  }
  std::printf("[ fourbar ] %s: N = %d %s: status '%.160s', steps %.0f, passes %.2f (max %.0f), max crank error %.3g rad, "
              "max coupler angle %.3g rad, first beyond %.3g at t = %.2f s, singular positions %d\n",
              name.c_str(), loops, args.c_str(), o.status.c_str(), s.number("steps"), s.number("passes_mean"),
              s.number("passes_max"), o.max_crank_error, o.max_coupler_angle, bound, o.first_beyond, o.engine_passes);
  std::filesystem::remove_all(out);
  return o;
}

// The verdict of the file header.
void expect_branch_or_where(const Outcome& o, double bound) {
  if (o.status == "ok") {
    EXPECT_EQ(o.exit_code, 0);
    EXPECT_LE(o.max_crank_error, bound) << "status ok, but off the reference from t = " << o.first_beyond << " s";
    EXPECT_LE(o.max_coupler_angle, bound) << "status ok, but a coupler turned (towards the crossed branch)";
    EXPECT_GE(o.rows, static_cast<std::size_t>(std::llround(kEndTime / kInterval)) + 1) << "not the whole 10 s";
    EXPECT_GE(o.engine_passes, 8) << "fewer singular positions than the reference's 10";
    return;
  }
  // Not ok: said by the run itself (not an interruption by the harness), with the step and t, and the
  // rows before that t on the branch.
  EXPECT_EQ(o.status.rfind("interrupted", 0), std::string::npos) << o.status;
  EXPECT_TRUE(o.exit_code == 3 || o.exit_code == 1) << "exit " << o.exit_code << ": " << o.status;
  EXPECT_NE(o.status.find("step "), std::string::npos) << o.status;
  ASSERT_GE(o.where, 0.0) << "no t in: " << o.status;
  EXPECT_TRUE(o.first_beyond < 0 || o.first_beyond >= o.where)
      << "off the reference from t = " << o.first_beyond << " s, but the status names t = " << o.where << " s: " << o.status;
}

// ---------------------------------------------------------------------------------------------
// Fixed steps: the scene's defaults (h = 1e-3, staggered, eps = 1e-12, tol 1e-10, max_passes 30).

TEST(FourBar, FixedStepOneLoopFollowsTheBranch) {
  // Measured: ok, 10000 steps, 2.00 passes, max crank error 6.0e-5 rad, couplers 3e-17 rad.
  const Outcome o = run_fourbar("fourbar-fixed-1", 1, "", kFixedStepBound);
  expect_branch_or_where(o, kFixedStepBound);
  EXPECT_EQ(o.status, "ok");  // both cranks carry the same load: no singular position is hard here
}

TEST(FourBar, FixedStepFortyLoopsFollowsTheBranchOrSaysWhere) {
  // Measured: ok_with_warnings, 5 of 10000 steps did not converge, the first at step 3210,
  // t = 3.21 s (the 4th singular position); on the branch within 1e-3 until t = 5.48 s, 0.60 rad
  // off at the end.
  const Outcome o = run_fourbar("fourbar-fixed-40", 40, "", kFixedStepBound);
  expect_branch_or_where(o, kFixedStepBound);
}

// The engine's usual eps = 1e-8 on the same scene: the self-stress rows of the singular positions are
// soft for 0.12 rad (about 25 steps) around each one, the cranks move apart there, and the constraint
// forces keep an undamped oscillation that every singular position amplifies (max |B v + dPhi/dt| of the
// committed steps 0.74 m/s, against 2.1e-6 m/s for N = 1 at this eps) while its energy is taken from the
// mechanism's (46 J of 311 J of kinetic energy). Every step converges (3.46 passes, max 5) and max |Phi|
// is 2.5e-4 m, so only the velocity-level check (docs/method.md 5.13) sees it: the rate rings from step
// to step from the first singular position on. Measured: ok_with_warnings at step 1359, t = 1.36 s
// (0.0069 m/s, max |v| 8.27 m/s); the crank first leaves the reference by 1e-3 rad at t = 2.32 s, and is
// 11.9 rad behind it at 10 s (the mechanism no longer turns over). N = 2, 5, 20, 40 warn at 1.27 to
// 1.59 s and leave the reference at 2.19 to 2.81 s; N = 1 stays ok (max 2.1e-6 m/s, no ringing).
TEST(FourBar, FixedStepAtTheUsualEpsFollowsTheBranchOrSaysWhere) {
  const Outcome o = run_fourbar("fourbar-fixed-eps8", 10, "--eps 1e-8", kFixedStepBound);
  expect_branch_or_where(o, kFixedStepBound);
  EXPECT_NE(o.status.find("velocity-level"), std::string::npos) << o.status;
}

TEST(FourBar, FixedStepOneLoopAtTheUsualEpsFollowsTheBranch) {
  const Outcome o = run_fourbar("fourbar-fixed-1-eps8", 1, "--eps 1e-8", kFixedStepBound);
  expect_branch_or_where(o, kFixedStepBound);
  EXPECT_EQ(o.status, "ok");
}

// staggered-projected at the usual eps: after each step q and v are projected onto the rows (docs/method.md
// 5.8), so the soft self-stress rows cannot let the cranks part. With 160 rows its projections are sparse
// (m > kDenseMaxRows; 213 s for the run while they were dense, about 1 s in-process now). Measured: ok, 2.00
// passes, max crank error 1.3e-4 rad.
TEST(FourBar, ProjectedFortyLoopsFollowsTheBranch) {
  const Outcome o = run_fourbar("fourbar-projected-40", 40, "--constraint-solver staggered-projected --eps 1e-8", kFixedStepBound);
  expect_branch_or_where(o, kFixedStepBound);
  EXPECT_EQ(o.status, "ok");
}

// ---------------------------------------------------------------------------------------------
// Error control, --rtol 1e-6 (atol = rtol), the scene's other defaults.

TEST(FourBar, ErrorControlledOneLoopFollowsTheBranch) {
  // Measured: ok, 21143 steps, none rejected, h from 1.1e-4 to 1.4e-3 s, max crank error 2.0e-4 rad
  // (bound 3.1e-3).
  const double bound = controlled_bound(1, 1e-6);
  // eps as the scene's (1e-12): the one chosen from rtol (1.5e-12) also follows the branch, but its
  // error control chases the constraint oscillation at the singular positions: 4.1 million steps,
  // 268078 rejected, 30 s in-process (measured), too long over ipc for a test.
  const Outcome o = run_fourbar("fourbar-rtol-1", 1, "--rtol 1e-6 --eps 1e-12", bound);
  expect_branch_or_where(o, bound);
  EXPECT_EQ(o.status, "ok");
}

// N >= 2 under --rtol 1e-6: the local error estimate (q - q_p)/3 sees the constraint oscillation of the
// singular positions (frequency sqrt(mu/eps), 1.7e6 rad/s at eps = 1e-12) and the step collapses:
// measured over direct, N = 40 took 2.2 million steps (h down to 4.8e-8 s) to reach t = 0.92 s in 150 s,
// N = 2 24.9 million steps to t = 1.38 s; at eps = 1e-8, N = 10 finished in 876 s (9.8 million steps,
// h down to 2.0e-7 s), status "ok", 0.56 rad off. With the stall guard (docs/method.md 5.12) and eps
// chosen from rtol it now stops and says where (measured: "100000 steps (the last of 3.77e-10 s) without
// reaching the next output time 2.69 s", after 140 s over ipc): DISABLED for that run time.
TEST(FourBar, DISABLED_ErrorControlledFortyLoopsFollowsTheBranchOrSaysWhere) {
  const double bound = controlled_bound(40, 1e-6);
  const Outcome o = run_fourbar("fourbar-rtol-40", 40, "--rtol 1e-6", bound);
  expect_branch_or_where(o, bound);
}

}  // namespace
}  // namespace stagger::test
