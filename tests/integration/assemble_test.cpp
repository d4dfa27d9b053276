// The scene's `assemble` through the three real processes over ipc (docs/method.md 2.1): the crank
// given only its angle and rate (the rod guessed 0.05 rad and 4 cm off, at rest) runs as the crank with
// its full consistent initial state, which both modules assemble from the same scene.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

TEST(AssembleRun, CrankFromItsAngleRunsAsTheFullScene) {
  std::string text = slurp(source_path("scenes/slider_crank.pbtxt"));
  const std::string rod_q = "initial_position: [-0.25268025514207865, 0.1936491673103709, 0.04999999999999999]";
  const std::string rod_v = "initial_velocity: [-6.523066620425702e-17, -0.4125879952440138, 1.263186419355512e-17]";
  ASSERT_NE(text.find(rod_q), std::string::npos);
  ASSERT_NE(text.find(rod_v), std::string::npos);
  text.replace(text.find(rod_v), rod_v.size(), "initial_velocity: [0, 0, 0]");
  text.replace(text.find(rod_q), rod_q.size(), "initial_position: [-0.2, 0.15, 0.03]");
  text += "assemble { keep: [\"theta\"] }\n";
  const std::string dir = fresh_dir("assemble-run");
  const std::string scene = dir + "/crank_assembled.pbtxt";
  std::ofstream(scene) << text;
  const std::string common = " --end-time 1 --no-plot --no-report";
  const CommandResult full = run_coordinator("--scene " + source_path("scenes/slider_crank.pbtxt") + common, dir + "/full");
  const CommandResult assembled = run_coordinator("--scene " + scene + common, dir + "/assembled");
  ASSERT_EQ(full.exit_code, 0) << full.output;
  ASSERT_EQ(assembled.exit_code, 0) << assembled.output;
  EXPECT_EQ(Summary(dir + "/assembled/summary.json").text("status"), "ok");
  const Csv a(dir + "/full/trajectory.csv"), b(dir + "/assembled/trajectory.csv");
  ASSERT_EQ(a.rows(), b.rows());
  ASSERT_EQ(a.rows(), 101u);
  // The assembled state is the scene's to 1e-13 (Assemble.*); over 1 s of the crank (100 steps, no
  // amplification beyond 10x) the rows agree to 1e-11 (measured: 5.3e-15).
  double worst = 0.0;
  for (const char* column : {"theta", "phi", "x", "y", "dtheta", "dphi", "dx", "dy"}) {
    for (std::size_t i = 0; i < a.rows(); ++i) worst = std::max(worst, std::abs(a.at(i, column) - b.at(i, column)));
  }
  EXPECT_LE(worst, 1e-11);
  std::printf("[ assemble ] max difference over 1 s: %.3g\n", worst);
  std::filesystem::remove_all(dir);
}

TEST(AssembleRun, AnUnknownCoordinateNamesTheFileAndLine) {
  const std::string dir = fresh_dir("assemble-bad");
  const std::string scene = dir + "/bad.pbtxt";
  std::ofstream(scene) << slurp(source_path("scenes/slider_crank.pbtxt")) << "assemble {\n  keep: [\"omega\"]\n}\n";
  const CommandResult r = run_coordinator("--scene " + scene + " --no-plot --no-report", dir + "/out");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("bad.pbtxt:"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("assemble.keep[0]: no coordinate named 'omega'"), std::string::npos) << r.output;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace stagger::test
