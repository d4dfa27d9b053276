// The command-line contract: the default run writes every output, bad input is named by file,
// line and field (or flag), and each program answers --help.
#include <gtest/gtest.h>

#include <fstream>

#include "test_support.hpp"

namespace stagger::test {
namespace {

// With no --scene the built-in slider-crank runs through three processes and writes
// trajectory.csv, summary.json and the PNG (gnuplot is installed by the README's commands).
TEST(Cli, DefaultRunWritesAllOutputs) {
  const std::string out = fresh_dir("default");
  const CommandResult r = run_command(bin_path("coordinator") + " --end-time 0.5 --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_EQ(s.text("scene"), "slider_crank");
  EXPECT_EQ(s.text("status"), "ok");
  EXPECT_EQ(s.number("steps"), 50.0);
  for (const char* key : {"method", "transport", "h", "end_time", "eps", "tol", "passes_mean", "passes_max",
                          "max_constraint_violation", "max_energy_drift", "wall_time_s", "messages", "bytes"}) {
    EXPECT_TRUE(s.has(key)) << key;
  }
  EXPECT_GT(s.number("dynamics_pid"), 0.0);
  EXPECT_NE(s.number("dynamics_pid"), s.number("constraint_pid"));  // two separate processes
  const Csv c(out + "/trajectory.csv");
  EXPECT_EQ(c.rows(), 51u);
  for (const char* name : {"t", "theta", "phi", "x", "y", "dtheta", "dphi", "dx", "dy", "passes", "max_abs_phi"}) {
    EXPECT_TRUE(c.has(name)) << name;
  }
  std::ifstream png(out + "/constraint_violation.png", std::ios::binary);
  char magic[4] = {};
  png.read(magic, 4);
  EXPECT_EQ(std::string(magic + 1, 3), "PNG") << s.text("plot");
}

// A module program or endpoint with a transport that runs the built-in modules is refused, not
// silently ignored.
TEST(Cli, ModuleProgramNeedsASocketTransport) {
  const std::string out = fresh_dir("module_inproc");
  for (const std::string& args : {std::string("--transport inproc --constraint-module /bin/true"),
                                  std::string("--transport direct --dynamics-module /bin/true"),
                                  std::string("--transport inproc --dynamics-endpoint ipc:///tmp/none --constraint-endpoint ipc:///tmp/none2")}) {
    const CommandResult r = run_command(bin_path("coordinator") + " --end-time 0.1 --no-plot --out " + out + " " + args);
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.output.find("needs a module process and a socket, but --transport"), std::string::npos) << r.output;
    EXPECT_NE(r.output.find("use --transport ipc or tcp"), std::string::npos) << r.output;
  }
}

std::string write_scene(const std::string& dir, const std::string& text) {
  const std::string path = dir + "/bad.pbtxt";
  std::ofstream(path) << text;
  return path;
}

const char* kGood = R"(name: "p"
bodies { name: "bob" particle { mass: 1 } initial_position: [1, 0] }
constraints { name: "rod" distance { a { body: "bob" } b { at { x: 0 y: 0 } } length: 1 } }
forces { gravity { g { y: -9.81 } } }
solver { step: 0.01 end_time: 0.1 }
)";

struct BadCase {
  const char* name;
  std::string text;
  std::string flags;
  std::vector<std::string> expected;  // substrings of the error
};

TEST(Cli, BadInputIsNamed) {
  std::string good = kGood;
  auto replace = [&](const std::string& from, const std::string& to) {
    std::string s = good;
    s.replace(s.find(from), from.size(), to);
    return s;
  };
  const std::vector<BadCase> cases = {
      {"syntax", replace("length: 1 }", "length: 1 ]"), "", {"bad.pbtxt:3:", "Expected"}},
      {"unknown_field", replace("mass: 1", "mas: 1"), "", {"bad.pbtxt:2:", "mas"}},
      {"unknown_body", replace("a { body: \"bob\" }", "a { body: \"bib\" }"), "",
       {"bad.pbtxt:3:", "constraints[0].distance.a.body", "unknown body 'bib'"}},
      {"zero_mass", replace("mass: 1", "mass: 0"), "", {"bad.pbtxt:2:", "bodies[0].particle.mass", "must be > 0"}},
      {"zero_length", replace("length: 1", "length: 0"), "", {"constraints[0].distance.length", "must be > 0"}},
      {"initial_violation", replace("[1, 0]", "[1.1, 0]"), "", {"violates constraint row 'rod'", "initial_tolerance"}},
      {"step", replace("step: 0.01", "step: -0.01"), "", {"bad.pbtxt:5:", "solver.step", "must be > 0"}},
      {"eps_flag", good, "--eps -1", {"--eps", ">= 0"}},
      {"end_time", good, "--end-time 0.105", {"--end-time", "not a whole number of steps"}},
      {"method", good, "--constraint-solver nosuch", {"unknown constraint solver 'nosuch'"}},
  };
  for (const auto& c : cases) {
    const std::string dir = fresh_dir(std::string("bad-") + c.name);
    const std::string path = write_scene(dir, c.text);
    const CommandResult r = run_command(bin_path("coordinator") + " --no-plot --timeout-ms 5000 --scene " + path +
                                        " --out " + dir + "/out " + c.flags);
    EXPECT_NE(r.exit_code, 0) << c.name << ": " << r.output;
    for (const auto& want : c.expected) {
      EXPECT_NE(r.output.find(want), std::string::npos) << c.name << ": expected '" << want << "' in:\n" << r.output;
    }
  }
}

TEST(Cli, EveryProgramAnswersHelp) {
  for (const char* program : {"coordinator", "dynamics_module", "constraint_module"}) {
    const CommandResult r = run_command(bin_path(program) + " --help");
    EXPECT_EQ(r.exit_code, 0) << program;
    EXPECT_NE(r.output.find("--scene"), std::string::npos) << program << ":\n" << r.output;
  }
}

}  // namespace
}  // namespace stagger::test
