// Issue 10, the rollback a rejected step needs: through the real processes, a step rolled back in both
// modules (Rollback to the constraint module; the dynamics module's step in progress is never
// committed) and run again leaves no trace: the trajectory is bit-identical to the run that never
// took the rejected step, over every transport, with the pass link and without, with events (locks
// that add rows), for every kind of solver state (lambda_d, Phi^n, the Baumgarte integral, the
// projection) and with Newton iteration. The test hook STAGGER_REJECT_EVERY=N rejects every N-th
// step once.
#include <cmath>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

struct Case {
  const char* name;
  std::string args;
};

void expect_no_trace(const Case& c, int every) {
  const std::string dir = fresh_dir(std::string("rollback-") + c.name + "-" + std::to_string(every));
  const CommandResult plain = run_coordinator(c.args, dir + "/plain");
  const CommandResult rejected =
      run_command("env STAGGER_REJECT_EVERY=" + std::to_string(every) + " " + bin_path("coordinator") + " --no-plot --out " +
                  dir + "/rejected " + c.args);
  ASSERT_TRUE(plain.exit_code == 0 || plain.exit_code == 3) << c.name << ": " << plain.output;  // 3: non-converged steps
  EXPECT_EQ(rejected.exit_code, plain.exit_code) << c.name << ": " << rejected.output;
  const Summary p(dir + "/plain/summary.json"), r(dir + "/rejected/summary.json");
  EXPECT_EQ(p.number("rejected_steps"), 0) << c.name;
  EXPECT_EQ(r.number("rejected_steps"), std::floor(p.number("steps") / every)) << c.name;
  EXPECT_GT(r.number("messages"), p.number("messages")) << c.name << ": the rejected steps were not run twice";
  EXPECT_TRUE(slurp(dir + "/plain/trajectory.csv") == slurp(dir + "/rejected/trajectory.csv"))
      << c.name << " (every " << every << "): the rollback left a trace in the trajectory";
  std::filesystem::remove_all(dir);
}

TEST(Rollback, ARejectedStepLeavesNoTraceOverEveryTransport) {
  const std::string crank = "--end-time 2";
  for (const Case& c : {Case{"ipc", crank}, Case{"ipc-no-pass-link", crank + " --pass-link off"},
                        Case{"tcp", crank + " --transport tcp"}, Case{"inproc", crank + " --transport inproc"},
                        Case{"direct", crank + " --transport direct"}}) {
    expect_no_trace(c, 1);
  }
}

TEST(Rollback, ARejectedStepLeavesNoTraceWithEventsAndEverySolverState) {
  const std::string locks = "--scene " + source_path("scenes/three_link_deploy_a.pbtxt");
  // The locks fire (rows are added) during the run: a rejected step at an event undoes it.
  const std::string plain = fresh_dir("rollback-events-check");
  ASSERT_EQ(run_coordinator(locks, plain).exit_code, 0);
  const Csv c(plain + "/trajectory.csv");
  EXPECT_LT(c.at(0, "active_rows"), c.at(c.rows() - 1, "active_rows")) << "no lock fired: the events were not exercised";
  std::filesystem::remove_all(plain);
  const std::string crank = "--end-time 2";
  for (const Case& k : {Case{"locks-ipc", locks}, Case{"locks-no-pass-link", locks + " --pass-link off"},
                        Case{"locks-direct", locks + " --transport direct"},
                        Case{"locks-baumgarte", locks + " --constraint-solver baumgarte"},
                        Case{"baumgarte2", crank + " --constraint-solver baumgarte2 --alpha 30 --beta 30"},
                        Case{"projected", crank + " --constraint-solver staggered-projected"},
                        Case{"position", crank + " --constraint-solver staggered-position --eps 1e-6"},
                        Case{"augmented", "--scene " + source_path("scenes/pendulum.pbtxt") +
                                              " --end-time 1 --constraint-solver augmented-lagrangian --eps 1e-3 --max-passes 200"},
                        Case{"newton", crank + " --iteration newton"}}) {
    expect_no_trace(k, 3);
  }
}

}  // namespace
}  // namespace stagger::test
