// Issue 10, first form of --rtol: error-controlled steps through the real processes. Each step's local
// error is estimated from the predictor, a step over the tolerance is rolled back in both modules and
// retaken smaller, and the rows come at the output times by Hermite interpolation. Figures measured on
// the pendulum (10 s, staggered, eps 0, pass tolerance 1e-12) against tests/reference/ref_pendulum.csv:
//   rtol 1e-3: 788 steps, error 1.9e-3;  1e-5: 7210 steps, 1.9e-5;  1e-7: 71932 steps, 4.1e-7.
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

const std::string kPendulum = "--scene " + source_path("scenes/pendulum.pbtxt") + " --reference " +
                              source_path("tests/reference/ref_pendulum.csv") + " --eps 0 --tol 1e-12";

TEST(ErrorControl, TheErrorFollowsTheTolerance) {
  const std::string dir = fresh_dir("rtol-follows");
  double previous = 1.0, first = 0.0, last = 0.0;
  std::int64_t previous_steps = 0;
  for (const char* rtol : {"1e-3", "1e-5", "1e-7"}) {
    const std::string out = dir + "/" + rtol;
    const CommandResult r = run_coordinator(kPendulum + " --transport direct --rtol " + rtol, out);
    ASSERT_EQ(r.exit_code, 0) << rtol << ": " << r.output;
    const Summary s(out + "/summary.json");
    EXPECT_EQ(s.text("status"), "ok") << rtol;
    const double err = s.number("trajectory_error_max");
    const auto steps = static_cast<std::int64_t>(s.number("steps"));
    // Two decades of rtol buy at least 10x in the error (measured 104x and 45x) and cost steps; the
    // error per unit step keeps the global error within 100x of rtol (measured 1.9x, 1.9x, 4.1x).
    EXPECT_LT(err, previous / 10.0) << rtol;
    EXPECT_LT(err, 100.0 * std::atof(rtol)) << rtol;
    EXPECT_GT(steps, previous_steps) << rtol;
    EXPECT_GT(s.number("h_max_used"), s.number("h_min_used")) << rtol << ": the steps did not vary";
    // Rows at the output times (the scene's 0.01 s) by interpolation: 1001 of them, t = j * 0.01.
    const Csv c(out + "/trajectory.csv");
    EXPECT_EQ(c.rows(), 1001u) << rtol;
    EXPECT_NEAR(c.at(500, "t"), 5.0, 1e-12) << rtol;
    if (first == 0.0) first = err;
    last = err;
    previous = err;
    previous_steps = steps;
  }
  EXPECT_LT(last / first, 1e-3);  // measured 2.1e-4 over four decades of rtol
  std::filesystem::remove_all(dir);
}

TEST(ErrorControl, EveryTransportTakesTheSameSteps) {
  const std::string dir = fresh_dir("rtol-transports");
  const std::string args = kPendulum + " --end-time 3 --rtol 1e-4";  // 690 steps, 9 rejected
  ASSERT_EQ(run_coordinator(args + " --transport direct", dir + "/direct").exit_code, 0);
  const std::string direct = slurp(dir + "/direct/trajectory.csv");
  const Summary d(dir + "/direct/summary.json");
  EXPECT_GT(d.number("rejected_steps"), 0) << "no step was rejected: the rollback path was not exercised";
  for (const std::string transport : {"ipc", "ipc --pass-link off", "tcp"}) {
    const std::string out = dir + "/t" + std::to_string(transport.size());
    const CommandResult r = run_coordinator(args + " --transport " + transport, out);
    ASSERT_EQ(r.exit_code, 0) << transport << ": " << r.output;
    const Summary s(out + "/summary.json");
    EXPECT_EQ(s.number("steps"), d.number("steps")) << transport;
    EXPECT_EQ(s.number("rejected_steps"), d.number("rejected_steps")) << transport;
    EXPECT_TRUE(slurp(out + "/trajectory.csv") == direct) << transport << ": not the in-process run's bits";
  }
  std::filesystem::remove_all(dir);
}

TEST(ErrorControl, WhatDoesNotGoWithRtolIsRefused) {
  const std::string dir = fresh_dir("rtol-refused");
  struct Refusal {
    std::string args, says;
  } refusals[] = {
      {"--rtol 1e-6 --predictor 2", "predictor: must be 1 with rtol"},
      {"--rtol 1e-6 --checkpoint-every 10", "--checkpoint-every: not with rtol yet"},
      {"--atol 1e-6", "atol: goes with rtol"},
      {"--rtol 2", "rtol: must be >= 0 and < 1"},
      {"--rtol 1e-6 --extrapolate 2", "--extrapolate: not with rtol"},
  };
  for (const Refusal& r : refusals) {
    const CommandResult got = run_coordinator(r.args, dir + "/x");
    EXPECT_NE(got.exit_code, 0) << r.args;
    EXPECT_NE(got.output.find(r.says), std::string::npos) << r.args << ": " << got.output;
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace stagger::test
