// Issue 10, the step size per step: the coordinator gives each step its own h (Predict.h, Pass.h,
// ConCommit.h, Step.h), which the dynamics module's trapezoid and the constraint solver's iteration
// matrix eps I + delta^2 S (and its histories, the Baumgarte integral) follow. The test hook
// STAGGER_VARY_STEPS=1 alternates 2h/3 and 4h/3 (every second step lands on t0 + k h): every transport,
// with the pass link and without, gives the same bits; the result differs from the fixed-step run
// (h reached the modules) and keeps the fixed-step run's accuracy against the reference.
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

struct Outcome {
  std::string trajectory;
  double error = 0, phi = 0;
};

Outcome run_with(const std::string& dir, const std::string& name, const std::string& args, bool vary) {
  const std::string out = dir + "/" + name;
  const CommandResult r = run_command(std::string(vary ? "env STAGGER_VARY_STEPS=1 " : "") + bin_path("coordinator") +
                                      " --no-plot --out " + out + " " + args);
  const Summary s(out + "/summary.json");
  // Steps alternating between 2h/3 and 4h/3 make staggered-position's constraint rate alternate with
  // them (measured: max |B v + dPhi/dt| 0.0212 against 0.0015 at fixed h, crank, eps 1e-6), which the
  // velocity-level check (docs/method.md 5.13) reports: a warning there, and only there, is expected.
  const bool velocity_warning = s.text("status").rfind("ok_with_warnings: the velocity-level", 0) == 0;
  EXPECT_TRUE(r.exit_code == 0 || (vary && r.exit_code == 3 && velocity_warning)) << name << ": " << r.output;
  return {slurp(out + "/trajectory.csv"), s.has("trajectory_error_max") ? s.number("trajectory_error_max") : 0.0,
          s.number("max_constraint_violation")};
}

TEST(VariableSteps, EveryTransportFollowsTheStepSizes) {
  const std::string dir = fresh_dir("variable-steps");
  const std::string pendulum = "--scene " + source_path("scenes/pendulum.pbtxt") + " --reference " +
                               source_path("tests/reference/ref_pendulum.csv") + " --output-interval 0.02";
  const Outcome fixed = run_with(dir, "fixed", pendulum + " --transport direct", false);
  const Outcome direct = run_with(dir, "direct", pendulum + " --transport direct", true);
  for (const std::string transport : {"ipc", "ipc --pass-link off", "tcp", "inproc"}) {
    const Outcome r = run_with(dir, "t" + std::to_string(transport.size()), pendulum + " --transport " + transport, true);
    EXPECT_TRUE(r.trajectory == direct.trajectory) << transport << ": not the in-process run's bits";
  }
  EXPECT_FALSE(direct.trajectory == fixed.trajectory) << "the step sizes did not reach the modules";
  // The trapezoid's error at steps of 2h/3 and 4h/3 against steps of h (measured: trajectory error
  // 5.67e-3 against 5.73e-3, max |Phi| 6.5e-4 against 4.9e-4, the drift growing with the larger step).
  EXPECT_GT(direct.error, 0.5 * fixed.error);
  EXPECT_LT(direct.error, 2.0 * fixed.error);
  EXPECT_GT(direct.phi, fixed.phi);
  EXPECT_LT(direct.phi, (4.0 / 3.0) * (4.0 / 3.0) * fixed.phi);
  std::filesystem::remove_all(dir);
}

TEST(VariableSteps, SolversWithStepDependentStateFollowToo) {
  const std::string dir = fresh_dir("variable-steps-solvers");
  const std::string crank = "--end-time 2 --output-interval 0.02";
  for (const std::string solver : {"baumgarte --gamma 10 --predictor 2", "staggered-projected", "staggered-position --eps 1e-6"}) {
    const std::string name = solver.substr(0, solver.find(' '));
    const Outcome direct = run_with(dir, name + "-direct", crank + " --transport direct --constraint-solver " + solver, true);
    const Outcome ipc = run_with(dir, name + "-ipc", crank + " --constraint-solver " + solver, true);
    const Outcome fixed = run_with(dir, name + "-fixed", crank + " --transport direct --constraint-solver " + solver, false);
    EXPECT_TRUE(ipc.trajectory == direct.trajectory) << name;
    EXPECT_FALSE(direct.trajectory == fixed.trajectory) << name;
    EXPECT_LT(direct.phi, 10.0 * fixed.phi + 1e-12) << name;
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace stagger::test
