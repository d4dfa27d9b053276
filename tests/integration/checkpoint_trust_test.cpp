// Issue 12, item 4: a checkpoint is not trusted blindly. One with a step outside the run, damaged bytes,
// no content, another h or other solver settings than the run's scene.pbtxt is refused with the reason
// and leaves the run's files as they were; flags that would change the run are refused with --resume,
// and --end-time moves its end (the result is the uninterrupted longer run's, bit for bit).
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_proto/messages.pb.h"
#include "test_support.hpp"

namespace stagger::test {
namespace {

namespace fs = std::filesystem;

const std::string kRun = "--end-time 1 --checkpoint-every 10";

// A finished 1-s crank run: its checkpoint is step 90's.
std::string run_with_checkpoints(const std::string& name) {
  const std::string out = fresh_dir(name);
  const CommandResult r = run_coordinator(kRun, out);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  return out;
}

CommandResult resume(const std::string& out, const std::string& flags = "") {
  return run_command(bin_path("coordinator") + " --no-plot --resume " + out + " " + flags);
}

wire::Checkpoint read(const std::string& path) {
  wire::Checkpoint c;
  std::ifstream in(path, std::ios::binary);
  EXPECT_TRUE(c.ParseFromIstream(&in)) << path;
  return c;
}

// Writes c with a valid checksum (as the coordinator computes it: FNV-1a 64 of the deterministic
// serialization with checksum = 0), so that only the changed field can be the reason for a refusal.
void write_valid(const std::string& path, wire::Checkpoint c) {
  c.clear_checksum();
  c.set_checksum(scene_model::message_digest(c));
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  ASSERT_TRUE(c.SerializeToOstream(&out));
}

// The refusal: exit code 2, the reason on stderr, and the run's files untouched.
void expect_refused(const std::string& out, const std::string& flags, const std::string& reason) {
  const std::string trajectory = slurp(out + "/trajectory.csv"), scene = slurp(out + "/scene.pbtxt");
  const CommandResult r = resume(out, flags);
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find(reason), std::string::npos) << "wanted: " << reason << "\ngot: " << r.output;
  EXPECT_EQ(slurp(out + "/trajectory.csv"), trajectory) << "trajectory.csv changed by a refused resume";
  EXPECT_EQ(slurp(out + "/scene.pbtxt"), scene) << "scene.pbtxt changed by a refused resume";
}

TEST(CheckpointTrust, StepOutsideTheRunIsRefused) {
  const std::string out = run_with_checkpoints("ck-step");
  const std::string path = out + "/checkpoint.pb";
  wire::Checkpoint c = read(path);
  ASSERT_EQ(c.step(), 90);
  c.set_step(-5);
  write_valid(path, c);
  expect_refused(out, "", "checkpoint.pb: its step -5 is not inside the run (1 to 99; end_time / h = 100 steps)");
  c.set_step(100);  // the last step: nothing left to run, which "ok" would hide
  write_valid(path, c);
  expect_refused(out, "", "checkpoint.pb: its step 100 is not inside the run");
  c.set_step(5000);
  write_valid(path, c);
  expect_refused(out, "", "checkpoint.pb: its step 5000 is not inside the run");
  fs::remove_all(out);
}

TEST(CheckpointTrust, DamagedOrEmptyFileIsRefused) {
  const std::string out = run_with_checkpoints("ck-damaged");
  const std::string path = out + "/checkpoint.pb";
  std::string bytes = slurp(path);
  ASSERT_GT(bytes.size(), 200u);
  for (std::size_t at : {bytes.size() / 3, bytes.size() / 2}) {
    std::string flipped = bytes;
    flipped[at] = static_cast<char>(flipped[at] ^ 0x10);  // one bit, inside the doubles
    std::ofstream(path, std::ios::binary | std::ios::trunc) << flipped;
    expect_refused(out, "", "checkpoint.pb: damaged");
  }
  std::ofstream(path, std::ios::binary | std::ios::trunc).flush();
  expect_refused(out, "", "checkpoint.pb: empty (0 bytes): nothing to resume");
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
  wire::Checkpoint old = read(path);
  old.clear_checksum();  // as written before checksums
  std::ofstream(path, std::ios::binary | std::ios::trunc) << old.SerializeAsString();
  expect_refused(out, "", "checkpoint.pb: has no checksum");
  fs::remove_all(out);
}

TEST(CheckpointTrust, OtherHOrSolverSettingsAreRefused) {
  const std::string out = run_with_checkpoints("ck-settings");
  const std::string scene = slurp(out + "/scene.pbtxt");
  auto edit = [&](const std::string& from, const std::string& to) {
    std::string text = scene;
    const auto at = text.find(from);
    ASSERT_NE(at, std::string::npos) << from;
    text.replace(at, from.size(), to);
    std::ofstream(out + "/scene.pbtxt", std::ios::trunc) << text;
  };
  edit("  step: 0.01\n", "  step: 0.005\n");  // the digest covers the model only: h is the checkpoint's to check
  expect_refused(out, "", "checkpoint.pb: written with other settings: h was 0.01, the run's scene.pbtxt says 0.005");
  edit("  eps: 1e-06\n", "  eps: 1e-08\n");
  expect_refused(out, "", "written with other settings: eps was 1e-06, the run's scene.pbtxt says 1e-08");
  edit("  constraint_solver: \"staggered\"\n", "  constraint_solver: \"penalty\"\n");
  expect_refused(out, "", "constraint_solver was 'staggered', the run's scene.pbtxt says 'penalty'");
  edit("  max_passes: 10\n", "  max_passes: 11\n");
  expect_refused(out, "", "max_passes was 10, the run's scene.pbtxt says 11");
  // A digest that differs is named with both values.
  std::ofstream(out + "/scene.pbtxt", std::ios::trunc) << scene;
  wire::Checkpoint c = read(out + "/checkpoint.pb");
  c.set_scene_digest(c.scene_digest() ^ 1);
  write_valid(out + "/checkpoint.pb", c);
  expect_refused(out, "", "checkpoint.pb: written for another scene (its digest ");
  fs::remove_all(out);
}

TEST(CheckpointTrust, FlagsThatWouldChangeTheRunAreRefusedEndTimeIsApplied) {
  const std::string out = run_with_checkpoints("ck-flags");
  for (const char* flag : {"--scene scenes/pendulum.pbtxt", "--out /tmp/elsewhere", "--constraint-solver penalty",
                           "--eps 1e-3", "--step 0.005", "--tol 1e-6", "--max-passes 3", "--output-interval 0.1"}) {
    const std::string name(flag, std::string(flag).find(' '));
    expect_refused(out, flag, name + " cannot be given with --resume");
  }
  // --end-time 2: resumed from step 90, the run goes on to 2 s; the same as a 2-s run never stopped.
  const CommandResult r = resume(out, "--end-time 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_EQ(s.number("steps"), 200);
  EXPECT_EQ(s.number("end_time"), 2);
  const std::string whole = fresh_dir("ck-flags-whole");
  ASSERT_EQ(run_coordinator("--end-time 2 --checkpoint-every 10", whole).exit_code, 0);
  EXPECT_EQ(slurp(out + "/trajectory.csv"), slurp(whole + "/trajectory.csv"));
  EXPECT_NE(slurp(out + "/scene.pbtxt").find("  end_time: 2\n"), std::string::npos);
  fs::remove_all(out);
  fs::remove_all(whole);
}

}  // namespace
}  // namespace stagger::test
