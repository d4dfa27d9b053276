// sweep --rtol (coordinator/src/sweep_main.cpp): a grid over the tolerance of the error-controlled
// steps (docs/method.md 5.10). Each row must be the run the coordinator makes with the same --rtol: the
// first step from the scene, eps, tol and max passes chosen from rtol, rows every 0.01 s. The reference
// is the coordinator itself (in-process runs are deterministic: the same steps, the same bits, printed
// by sweep with 6 digits).
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

// Within the 6 significant digits sweep prints (%.6g): relative 5e-6, bound 1e-5.
void expect_printed(double printed, double exact, const char* what) {
  EXPECT_LE(std::abs(printed - exact), 1e-5 * std::abs(exact)) << what << ": sweep " << printed << ", coordinator " << exact;
}

TEST(SweepRtol, EachRowIsTheCoordinatorsErrorControlledRun) {
  const std::string dir = fresh_dir("sweep-rtol");
  const std::string scene = source_path("scenes/pendulum.pbtxt");
  const CommandResult sweep = run_command(bin_path("sweep") + " --scene " + scene + " --reference-dir " +
                                          source_path("tests/reference") + " --repeat 1 --transport direct --end-time 2" +
                                          " --rtol 1e-3,1e-5 --out " + dir + "/sweep");
  ASSERT_EQ(sweep.exit_code, 0) << sweep.output;
  const Csv rows(dir + "/sweep/sweep.csv");
  ASSERT_EQ(rows.rows(), 2u);
  EXPECT_EQ(rows.at(0, "rtol"), 1e-3);
  EXPECT_EQ(rows.at(1, "rtol"), 1e-5);

  const CommandResult run = run_coordinator("--scene " + scene + " --reference " + source_path("tests/reference/ref_pendulum.csv") +
                                                " --transport direct --end-time 2 --rtol 1e-5 --output-interval 0.01",
                                            dir + "/coordinator");
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const Summary s(dir + "/coordinator/summary.json");
  EXPECT_EQ(rows.at(1, "steps"), s.number("steps"));
  EXPECT_EQ(rows.at(1, "rejected_steps"), s.number("rejected_steps"));
  EXPECT_GT(rows.at(1, "rejected_steps") + rows.at(0, "rejected_steps"), 0.0) << "no step was rejected: the column is untested";
  EXPECT_EQ(rows.at(1, "max_passes"), s.number("max_passes"));
  expect_printed(rows.at(1, "eps"), s.number("eps"), "eps (chosen from rtol)");
  expect_printed(rows.at(1, "tol"), s.number("tol"), "tol (chosen from rtol)");
  expect_printed(rows.at(1, "h"), s.number("h"), "h (the first step, the scene's)");
  expect_printed(rows.at(1, "trajectory_error_max"), s.number("trajectory_error_max"), "trajectory_error_max");
  expect_printed(rows.at(1, "h_min_used"), s.number("h_min_used"), "h_min_used");
  // Two decades of rtol: the error falls (docs/method.md 5.10 measured about 100x on 10 s), bound 10x.
  EXPECT_LT(rows.at(1, "trajectory_error_max"), rows.at(0, "trajectory_error_max") / 10.0);
  EXPECT_TRUE(std::filesystem::exists(dir + "/sweep/wp_error_pendulum.png") || sweep.output.find("no gnuplot") != std::string::npos)
      << sweep.output;
  std::filesystem::remove_all(dir);
}

TEST(SweepRtol, AToleranceOutsideTheRangeIsRefused) {
  const std::string dir = fresh_dir("sweep-rtol-refused");
  for (const char* bad : {"1", "-1e-6", "x"}) {
    const CommandResult r = run_command(bin_path("sweep") + " --repeat 1 --rtol " + bad + " --out " + dir);
    EXPECT_NE(r.exit_code, 0) << bad << ": " << r.output;
    EXPECT_NE(r.output.find(std::string("--rtol: must be a number >= 0 and < 1 (0: fixed steps), got ") + bad), std::string::npos)
        << bad << ": " << r.output;
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace stagger::test
