// A user's own constraint solver: examples/penalty_solver, built as a separate CMake project
// against only the .proto files, started with --constraint-module, gives the built-in penalty
// method's trajectory to rounding.
#include <gtest/gtest.h>

#include <cmath>

#include "test_support.hpp"

namespace stagger::test {
namespace {

#ifdef STAGGER_HAVE_EXAMPLES
TEST(UserSolver, ExamplePenaltyMatchesBuiltIn) {
  const std::string args = "--scene " + source_path("scenes/pendulum.pbtxt") +
                           " --constraint-solver penalty --eps 1e-3 --step 0.01 --end-time 3 --tol 1e-10 --max-passes 50";
  const std::string builtin = fresh_dir("user-builtin"), user = fresh_dir("user-example");
  const CommandResult a = run_coordinator(args, builtin);
  ASSERT_EQ(a.exit_code, 0) << a.output;
  const CommandResult b =
      run_coordinator(args + " --constraint-module " + std::string(STAGGER_EXAMPLES_DIR) + "/penalty_solver/penalty_solver", user);
  ASSERT_EQ(b.exit_code, 0) << b.output;
  const Csv x(builtin + "/trajectory.csv"), y(user + "/trajectory.csv");
  ASSERT_EQ(x.rows(), 301u);
  ASSERT_EQ(y.rows(), x.rows());
  double worst = 0.0;
  for (std::size_t i = 0; i < x.rows(); ++i) {
    for (const char* c : {"x", "y", "vx", "vy", "lambda_rod", "phi_rod"}) {
      worst = std::max(worst, std::abs(x.at(i, c) - y.at(i, c)) / (1.0 + std::abs(x.at(i, c))));
    }
  }
  // Both compute Phi = dx^2 + dy^2 - L^2 and lambda = Phi/eps; only operation order can differ.
  EXPECT_LE(worst, 1e-12);
  EXPECT_EQ(Summary(user + "/summary.json").number("passes_mean"), Summary(builtin + "/summary.json").number("passes_mean"));
}

// The example refuses a scene it cannot model, with a clear error, and the coordinator says so.
TEST(UserSolver, ExampleRefusesUnsupportedScene) {
  const std::string out = fresh_dir("user-refuse");
  const CommandResult r = run_coordinator("--scene " + source_path("scenes/slider_crank.pbtxt") +
                                              " --constraint-solver penalty --eps 1e-3 --timeout-ms 5000 --constraint-module " +
                                              std::string(STAGGER_EXAMPLES_DIR) + "/penalty_solver/penalty_solver",
                                          out);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("constraint module (pid"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("exited with status 2"), std::string::npos) << r.output;
}
#endif

}  // namespace
}  // namespace stagger::test
