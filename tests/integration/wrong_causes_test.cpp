// Issue 12 item 11, "clear messages, right causes": each input below used to be refused (or let through)
// with a message naming another cause. Each test runs the real program and checks its exit status and
// that the message names the real cause and the flag, file or field.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "test_support.hpp"

namespace stagger::test {
namespace {

namespace fs = std::filesystem;

// The pendulum of cli_test.cpp: 10 steps of 0.01 s.
const char* kPendulum = R"(name: "p"
bodies { name: "bob" particle { mass: 1 } initial_position: [1, 0] }
constraints { name: "rod" distance { a { body: "bob" } b { at { x: 0 y: 0 } } length: 1 } }
forces { gravity { g { y: -9.81 } } }
solver { step: 0.01 end_time: 0.1 }
)";

// The same scene in protobuf's JSON mapping.
const char* kPendulumJson = R"({"name": "p",
 "bodies": [{"name": "bob", "particle": {"mass": 1}, "initialPosition": [1, 0]}],
 "constraints": [{"name": "rod", "distance": {"a": {"body": "bob"}, "b": {"at": {"x": 0, "y": 0}}, "length": 1}}],
 "forces": [{"gravity": {"g": {"y": -9.81}}}],
 "solver": {"step": 0.01, "endTime": 0.1}}
)";

const char* kBom = "\xEF\xBB\xBF";

std::string write_file(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

bool has(const CommandResult& r, const std::string& text) { return r.output.find(text) != std::string::npos; }

// Case 1. T/h past 2^53 used to read as "not a whole number of steps" (llround of 1e19 overflows).
TEST(WrongCauses, StepCountPastTheLimitIsNamed) {
  const std::string dir = fresh_dir("wc-steps");
  struct Case {
    std::string args, flag;
  };
  for (const Case& c : {Case{"--end-time 1e17", "--end-time: "}, Case{"--step 1e-300", "--step: "},
                        Case{"--output-interval 1e300", "--output-interval: "}}) {
    const CommandResult r = run_coordinator("--transport direct " + c.args, dir + "/out");
    EXPECT_EQ(r.exit_code, 2) << c.args << ": " << r.output;
    EXPECT_TRUE(has(r, c.flag)) << c.args << ": " << r.output;
    EXPECT_TRUE(has(r, "is too large: at most 9007199254740992 (2^53) steps")) << c.args << ": " << r.output;
    EXPECT_FALSE(has(r, "not a whole")) << c.args << ": " << r.output;
  }
  // From the scene file: the field and its line.
  std::string text = kPendulum;
  text.replace(text.find("end_time: 0.1"), 13, "end_time: 1e17");
  const std::string scene = write_file(dir + "/long.pbtxt", text);
  const CommandResult r = run_coordinator("--transport direct --scene " + scene, dir + "/out");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_TRUE(has(r, "long.pbtxt:5:")) << r.output;
  EXPECT_TRUE(has(r, "solver.end_time: the step count T/h = 1e+17 s / 0.01 s = 1e+19 is too large")) << r.output;
}

// Case 2. A directory, a missing, an empty or an unreadable scene file used to read as "the time step h
// is missing" (an empty scene) or only "cannot open".
TEST(WrongCauses, SceneThatCannotBeReadIsNamed) {
  const std::string dir = fresh_dir("wc-scene");
  fs::create_directories(dir + "/folder.pbtxt");
  write_file(dir + "/empty.pbtxt", "");
  struct Case {
    std::string scene, expected;
  };
  for (const Case& c : {Case{dir + "/folder.pbtxt", "folder.pbtxt: is a directory, not a scene file (.pbtxt or .json)"},
                        Case{dir + "/none.pbtxt", "none.pbtxt: no such scene file"},
                        Case{dir + "/empty.pbtxt", "empty.pbtxt: the scene file is empty"},
                        // opens, but read(2) fails with EIO at offset 0 (as any user, root included)
                        Case{"/proc/self/mem", "/proc/self/mem: cannot read the scene file: Input/output error"}}) {
    const CommandResult r = run_coordinator("--transport direct --scene " + c.scene, dir + "/out");
    EXPECT_EQ(r.exit_code, 2) << c.scene << ": " << r.output;
    EXPECT_TRUE(has(r, c.expected)) << c.scene << ": expected '" << c.expected << "' in:\n" << r.output;
    EXPECT_FALSE(has(r, "time step h is missing")) << c.scene << ": " << r.output;
  }
}

TEST(WrongCauses, SceneWithoutReadPermissionIsNamed) {
  const std::string dir = fresh_dir("wc-noread");
  const std::string scene = write_file(dir + "/locked.pbtxt", kPendulum);
  fs::permissions(scene, fs::perms::none);
  // Root reads a file without read permission: as root, the coordinator runs as nobody (uid 65534).
  const std::string as = ::geteuid() == 0 ? "setpriv --reuid=65534 --regid=65534 --clear-groups " : "";
  const CommandResult r =
      run_command(as + bin_path("coordinator") + " --no-plot --transport direct --scene " + scene + " --out " + dir + "/out");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_TRUE(has(r, "locked.pbtxt: cannot open the scene file: Permission denied")) << r.output;
}

// Case 3. CLI11's PositiveNumber printed the range of a double (300 digits) for 0, and only "Could not
// convert" past an int.
TEST(WrongCauses, TimeoutOutOfRangeIsNamed) {
  const std::string rule = "must be a whole number of milliseconds from 1 to 86400000, got ";
  for (const std::string value : {"0", "-5", "99999999999", "86400001", "1.5", "soon"}) {
    const CommandResult r = run_command(bin_path("coordinator") + " --no-plot --timeout-ms " + value);
    EXPECT_NE(r.exit_code, 0) << value << ": " << r.output;
    EXPECT_TRUE(has(r, "--timeout-ms: " + rule + value)) << value << ": " << r.output;
    EXPECT_FALSE(has(r, "179769313486")) << value << ": " << r.output;
  }
  const std::string scene = source_path("scenes/pendulum.pbtxt");
  for (const char* program : {"dynamics_module", "constraint_module"}) {
    const CommandResult r = run_command(bin_path(program) + " --scene " + scene + " --idle-timeout-ms 0");
    EXPECT_NE(r.exit_code, 0) << program << ": " << r.output;
    EXPECT_TRUE(has(r, "--idle-timeout-ms: " + rule + "0")) << program << ": " << r.output;
  }
  const CommandResult negative = run_command(bin_path("coordinator") + " --no-plot --checkpoint-every -1");
  EXPECT_TRUE(has(negative, "--checkpoint-every: must be a whole number of steps from 0 to 1000000000000, got -1"))
      << negative.output;
  const CommandResult r = run_command(bin_path("sweep") + " --repeat 0");
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_TRUE(has(r, "--repeat: must be a whole number from 1 to 1000000, got 0")) << r.output;
}

// Case 4. sweep exited 0 when its runs failed; now 1 when any failed, with the count on stderr.
TEST(WrongCauses, SweepWithFailedRunsExitsNonZero) {
  const std::string dir = fresh_dir("wc-sweep");
  const std::string sweep = bin_path("sweep") + " --scene " + source_path("scenes/pendulum.pbtxt") + " --reference-dir " +
                            source_path("tests/reference") + " --repeat 1 --transport direct";
  const CommandResult all = run_command(sweep + " --end-time 1e17 --out " + dir + "/all");
  EXPECT_EQ(all.exit_code, 1) << all.output;
  EXPECT_TRUE(has(all, "sweep: 1 of 1 runs failed")) << all.output;
  EXPECT_TRUE(has(all, "the step count T/h")) << all.output;
  EXPECT_TRUE(fs::exists(dir + "/all/sweep.csv"));

  // 0.1 s is 10 steps of 0.01 s but not a whole number of steps of 0.003 s.
  const CommandResult some = run_command(sweep + " --end-time 0.1 --step 0.01,0.003 --out " + dir + "/some");
  EXPECT_EQ(some.exit_code, 1) << some.output;
  EXPECT_TRUE(has(some, "sweep: 1 of 2 runs failed")) << some.output;
  EXPECT_TRUE(has(some, "not a whole number of steps of 0.003 s")) << some.output;

  const CommandResult none = run_command(sweep + " --end-time 0.1 --step 0.01 --out " + dir + "/none");
  EXPECT_EQ(none.exit_code, 0) << none.output;
  EXPECT_FALSE(has(none, "failed")) << none.output;
}

// Case 5. --trace onto one of the run's own outputs interleaved both files and exited 0.
TEST(WrongCauses, TraceOntoAnOutputOfTheRunIsRefused) {
  const std::string dir = fresh_dir("wc-trace");
  const std::string scene = write_file(dir + "/p.pbtxt", kPendulum);
  const std::string out = dir + "/out";
  fs::create_directories(out);  // as after an earlier run: the link below resolves
  fs::create_directory_symlink(out, dir + "/link");
  struct Case {
    std::string trace, names;
  };
  for (const Case& c : {Case{out + "/trajectory.csv", out + "/trajectory.csv"}, Case{out + "/summary.json", out + "/summary.json"},
                        Case{out + "/scene.pbtxt", out + "/scene.pbtxt"}, Case{out + "/checkpoint.pb", out + "/checkpoint.pb"},
                        Case{out + "/messages.rec", out + "/messages.rec"},
                        Case{dir + "/out/../out/trajectory.csv", out + "/trajectory.csv"},
                        Case{dir + "/link/summary.json", out + "/summary.json"}}) {
    const CommandResult r = run_coordinator("--transport direct --record --scene " + scene + " --trace " + c.trace, out);
    EXPECT_EQ(r.exit_code, 2) << c.trace << ": " << r.output;
    EXPECT_TRUE(has(r, "--trace " + c.trace + ": is the same file as the run's output " + c.names)) << c.trace << ": " << r.output;
    EXPECT_FALSE(fs::exists(out + "/trajectory.csv")) << c.trace << ": the run started";
  }
  // The scene file itself, and the default output folder (results/<scene>-<method> under the working directory).
  const CommandResult self = run_coordinator("--transport direct --scene " + scene + " --trace " + scene, out);
  EXPECT_EQ(self.exit_code, 2) << self.output;
  EXPECT_TRUE(has(self, "is the same file as the scene file " + scene)) << self.output;
  const CommandResult by_default = run_command("sh -c 'cd " + dir + " && " + bin_path("coordinator") +
                                               " --no-plot --transport direct --end-time 0.1 --trace results/slider_crank-staggered/summary.json'");
  EXPECT_EQ(by_default.exit_code, 2) << by_default.output;
  EXPECT_TRUE(has(by_default, "is the same file as the run's output results/slider_crank-staggered/summary.json"))
      << by_default.output;

  // A trace of its own name in the output folder is fine.
  const CommandResult ok = run_coordinator("--transport direct --scene " + scene + " --trace " + out + "/trace.csv", out);
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_EQ(slurp(out + "/trace.csv").rfind("module,step,", 0), 0u);
  EXPECT_EQ(Summary(out + "/summary.json").text("status"), "ok");
}

// Case 6. Only a lower-case ".json" was read as JSON; "scene.JSON" went to the text parser.
TEST(WrongCauses, SceneExtensionIsCaseInsensitive) {
  const std::string dir = fresh_dir("wc-ext");
  for (const char* name : {"scene.JSON", "scene.Json", "scene.json"}) {
    const std::string scene = write_file(dir + "/" + name, kPendulumJson);
    const CommandResult r = run_coordinator("--transport direct --scene " + scene, dir + "/out");
    EXPECT_EQ(r.exit_code, 0) << name << ": " << r.output;
    EXPECT_EQ(Summary(dir + "/out/summary.json").number("steps"), 10.0) << name;  // 0.1 s / 0.01 s
  }
  const std::string upper = write_file(dir + "/scene.PBTXT", kPendulum);
  const CommandResult r = run_coordinator("--transport direct --scene " + upper, dir + "/out");
  EXPECT_EQ(r.exit_code, 0) << r.output;
}

// Case 7. A UTF-8 byte-order mark (some editors write one) read as "non ascii codepoint 239".
TEST(WrongCauses, ByteOrderMarkIsSkipped) {
  const std::string dir = fresh_dir("wc-bom");
  for (const auto& [name, text] : {std::pair<std::string, std::string>{"bom.pbtxt", kPendulum}, {"bom.json", kPendulumJson}}) {
    const std::string scene = write_file(dir + "/" + name, kBom + text);
    const CommandResult r = run_coordinator("--transport direct --scene " + scene, dir + "/out");
    EXPECT_EQ(r.exit_code, 0) << name << ": " << r.output;
    EXPECT_FALSE(has(r, "non ascii")) << name << ": " << r.output;
  }
  // Line and column as an editor shows them (the mark takes no column): ']' is column 11 of line 1,
  // and a bad field on line 2 stays on line 2.
  std::string text = kPendulum;
  text.replace(text.find("name: \"p\""), 9, "name: \"p\" ]");
  const CommandResult syntax = run_coordinator("--scene " + write_file(dir + "/syntax.pbtxt", kBom + text), dir + "/out");
  EXPECT_EQ(syntax.exit_code, 2) << syntax.output;
  EXPECT_TRUE(has(syntax, "syntax.pbtxt:1:11: ")) << syntax.output;
  text = kPendulum;
  text.replace(text.find("mass: 1"), 7, "mass: 0");
  const CommandResult field = run_coordinator("--scene " + write_file(dir + "/mass.pbtxt", kBom + text), dir + "/out");
  EXPECT_EQ(field.exit_code, 2) << field.output;
  EXPECT_TRUE(has(field, "mass.pbtxt:2:")) << field.output;
  EXPECT_TRUE(has(field, "bodies[0].particle.mass")) << field.output;
}

// Issue 12, item 10: the set-up is timed apart from the handshake, and a Hello that times out says
// what to raise (a module builds its model before it answers; a 1 ms timeout cannot cover that).
TEST(WrongCauses, HandshakeTimedApartAndItsTimeoutSaysWhatToRaise) {
  const std::string out = fresh_dir("wc-handshake");
  const CommandResult ok = run_command(bin_path("coordinator") + " --no-plot --end-time 0.1 --out " + out + "/ok");
  ASSERT_EQ(ok.exit_code, 0) << ok.output;
  const Summary s(out + "/ok/summary.json");
  EXPECT_GT(s.number("model_setup_time_s"), 0.0);
  EXPECT_GT(s.number("handshake_time_s"), 0.0);
  EXPECT_LE(s.number("model_setup_time_s") + s.number("handshake_time_s"), s.number("setup_time_s"));
  const CommandResult slow = run_command(bin_path("coordinator") + " --no-plot --timeout-ms 1 --end-time 0.1 --out " + out + "/slow");
  EXPECT_EQ(slow.exit_code, 1) << slow.output;
  EXPECT_TRUE(has(slow, "did not answer Hello within 1 ms: a module loads the scene and builds its model before it answers "
                        "Hello (the coordinator's own set-up of this model took "))
      << slow.output;
  EXPECT_TRUE(has(slow, "s); for a large scene raise --timeout-ms")) << slow.output;
  std::filesystem::remove_all(out);
}

}  // namespace
}  // namespace stagger::test
