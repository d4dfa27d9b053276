// Issue 10, "never a silent wrong answer", for fixed steps: a run whose passes do not converge does
// not end "ok". By default it finishes with status ok_with_warnings (the count, the first step and t)
// and exit status 3, said on stderr; --on-nonconverged fail stops it at the first such step.
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

// Two passes cannot bring max |Phi^(j) - Phi^(j-1)| below 1e-15 on the swinging pendulum: every step
// but the first (from rest, where the passes hardly move Phi) is non-converged.
const std::string kStarved = "--scene " + source_path("scenes/pendulum.pbtxt") + " --end-time 0.5 --max-passes 2 --tol 1e-15";

TEST(NonConverged, WarnedByDefaultNeverOk) {
  const std::string out = fresh_dir("nonconverged-warn");
  const CommandResult r = run_coordinator(kStarved, out);
  EXPECT_EQ(r.exit_code, 3) << r.output;
  const Summary s(out + "/summary.json");
  const std::string status = s.text("status");
  EXPECT_EQ(status.rfind("ok_with_warnings: 49 of 50 steps did not converge within max_passes 2 (tol 1e-15), "
                         "the first at step 2, t = 0.02 s",
                         0),
            0u)
      << status;
  EXPECT_EQ(s.number("nonconverged_steps"), 49);
  EXPECT_EQ(s.number("steps"), 50);
  EXPECT_NE(r.output.find("coordinator: run finished with warnings: ok_with_warnings: 49 of 50 steps"), std::string::npos)
      << r.output;
  std::filesystem::remove_all(out);
}

TEST(NonConverged, FailStopsAtTheFirstKeepingTheRowsBefore) {
  const std::string out = fresh_dir("nonconverged-fail");
  const CommandResult r = run_coordinator(kStarved + " --on-nonconverged fail", out);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_EQ(s.text("status").rfind("solver_failed: the passes did not converge: 2 passes (max_passes 2) without "
                                   "max |Phi^(j) - Phi^(j-1)| <= tol 1e-15; --on-nonconverged fail stops the run here",
                                   0),
            0u)
      << s.text("status");
  EXPECT_NE(s.text("status").find("(step 2, t = 0.02 s)"), std::string::npos) << s.text("status");
  EXPECT_EQ(Csv(out + "/trajectory.csv").rows(), 2u);  // rows 0 and 1: the non-converged step is not written
  std::filesystem::remove_all(out);
}

TEST(NonConverged, ConvergedRunStaysOkAndResumedCountsCarryOn) {
  const std::string ok = fresh_dir("nonconverged-none");
  const CommandResult r = run_coordinator("--scene " + source_path("scenes/pendulum.pbtxt") + " --end-time 0.5", ok);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(Summary(ok + "/summary.json").text("status"), "ok");
  // Resumed from a checkpoint, the count and the first step carry on.
  const std::string resumed = fresh_dir("nonconverged-resume");
  ASSERT_EQ(run_coordinator(kStarved + " --checkpoint-every 20", resumed).exit_code, 3);
  const CommandResult again = run_command(bin_path("coordinator") + " --no-plot --resume " + resumed);
  EXPECT_EQ(again.exit_code, 3) << again.output;
  EXPECT_NE(Summary(resumed + "/summary.json").text("status").find("49 of 50 steps did not converge within max_passes 2 "
                                                                    "(tol 1e-15), the first at step 2,"),
            std::string::npos);
  std::filesystem::remove_all(ok);
  std::filesystem::remove_all(resumed);
}

}  // namespace
}  // namespace stagger::test
