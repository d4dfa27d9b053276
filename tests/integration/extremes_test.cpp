// The extremes: every constraint solver at eps from 1e-2 down to 0 and h from 1e-4 up to 0.1, on
// the pendulum, its duplicated row and the singular three-link scene. Each run must either finish
// within its stated accuracy or stop with a diagnosis (a code, the step, t, every committed row
// kept): never crash, hang or finish with garbage. The known limits of METHOD.md must be reported
// as such. Transport direct (the same modules and messages, no sockets) keeps the 189 runs fast.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "test_support.hpp"

namespace stagger::test {
namespace {

struct Outcome {
  bool ok = false;      // every step computed: status ok, or ok_with_warnings (non-converged steps)
  bool warned = false;  // ok_with_warnings
  std::string status;
  double max_phi = 0, steps = 0, energy = 0;
  double max_lambda = 0;  // max abs lambda over the run's rows and steps
};

Outcome run_case(const std::string& name, const std::string& args) {
  const std::string out = fresh_dir(name);
  const CommandResult r = run_command(bin_path("coordinator") + " --no-plot --transport direct --out " + out + " " + args);
  // Never a crash (a signal: exit code > 128) nor a hang (run_command's timeout: 124).
  EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 1 || r.exit_code == 3) << name << ": exit " << r.exit_code << "\n"
                                                                         << r.output;
  const Summary s(out + "/summary.json");
  const std::string status = s.text("status");
  const bool warned = status.rfind("ok_with_warnings: ", 0) == 0;
  Outcome o{status == "ok" || warned, warned, status, s.number("max_constraint_violation"), s.number("steps"),
            s.number("max_energy_drift")};
  // Exit status 0 only for "ok"; 3 for a run that finished with non-converged steps (never silent).
  EXPECT_EQ(r.exit_code, status == "ok" ? 0 : warned ? 3 : 1) << name << ": " << status;
  // A warning says why: non-converged steps, or the velocity-level check (docs/method.md 5.13).
  if (warned) {
    EXPECT_TRUE(s.number("nonconverged_steps") > 0.0 || s.number("first_velocity_warning_step") > 0.0) << name;
  } else if (status == "ok") {
    EXPECT_EQ(s.number("nonconverged_steps"), 0.0) << name;
    EXPECT_EQ(s.number("first_velocity_warning_step"), 0.0) << name;
  }
  // Every committed step is in the trajectory, as whole rows (the output interval is the step here).
  const Csv c(out + "/trajectory.csv");
  for (const auto& column : c.names()) {
    if (column.rfind("lambda_", 0) != 0) continue;
    for (std::size_t i = 0; i < c.rows(); ++i) o.max_lambda = std::max(o.max_lambda, std::abs(c.at(i, column)));
  }
  const bool refused = o.status.rfind("handshake", 0) == 0;  // before step 0: no row yet
  EXPECT_EQ(static_cast<double>(c.rows()), refused ? 0.0 : o.steps + 1) << name;
  if (!o.ok) {
    // A diagnosis: the error code first, and where.
    const bool coded = o.status.rfind("solver_failed", 0) == 0 || o.status.rfind("handshake", 0) == 0 ||
                       o.status.rfind("bad_scene", 0) == 0;
    EXPECT_TRUE(coded) << name << ": " << o.status;
    if (o.status.rfind("handshake", 0) != 0) {
      EXPECT_NE(o.status.find("step "), std::string::npos) << name << ": " << o.status;
    }
  } else {
    EXPECT_TRUE(std::isfinite(o.max_phi)) << name;
  }
  return o;
}

TEST(Extremes, EverySolverFinishesAccuratelyOrSaysWhy) {
  const char* methods[] = {"staggered", "staggered-position", "staggered-projected", "baumgarte",
                           "baumgarte2", "penalty", "augmented-lagrangian"};
  const char* eps_list[] = {"1e-2", "1e-8", "0"};
  struct Step {
    const char* h;
    const char* end;
  } steps[] = {{"1e-4", "0.5"}, {"1e-2", "10"}, {"0.1", "10"}};
  // The stated accuracy of a finished run: the scene's figure at h = 0.01 (pendulum 4.9e-4 = delta^2
  // 2 g L, T3; three-link B 5e-3, T14; staggered-projected 1e-12 (R1, here 1e-9) and 5e-5 on the
  // three-link's double root (R7)), times 3, grown as h^2 above h = 0.01 (the trapezoid's order) and
  // not shrunk below it (a lock's overshoot is not O(h^2)); plus 2 eps max|lambda| (the run's own) for
  // the schemes without position feedback, which hold Phi = eps (lambda - lambda0), and for
  // staggered-projected where S is singular (its projection is regularized by eps: docs/limits.md).
  struct Scene {
    const char* name;
    std::string args;
    double phi_at_h001, phi_projected;
    bool singular;
  } scenes[] = {{"pendulum", "--scene " + source_path("scenes/pendulum.pbtxt"), 4.9e-4, 1e-9, false},
                {"redundant", "--scene " + source_path("scenes/pendulum_redundant.pbtxt"), 4.9e-4, 1e-9, false},
                {"three-link-b", "--scene " + source_path("scenes/three_link_deploy_b.pbtxt") + " --tol 1e-4", 5e-3, 5e-5,
                 true}};
  int finished = 0, warned = 0, stopped = 0;
  std::string table;
  for (const auto& sc : scenes) {
    for (const char* m : methods) {
      for (const char* eps : eps_list) {
        for (const auto& st : steps) {
          const std::string name = std::string("x-") + sc.name + "-" + m + "-" + eps + "-" + st.h;
          const Outcome o = run_case(name, sc.args + " --constraint-solver " + m + " --eps " + eps + " --step " + st.h +
                                               " --end-time " + st.end + " --max-passes 30");
          if (o.ok) {
            ++finished;
            if (o.warned) ++warned;
            // Without position feedback the staggered schemes and penalty hold Phi = eps (lambda - lambda0)
            // (METHOD.md section 1), so their stated accuracy grows with eps.
            const std::string method = m;
            const double h = std::atof(st.h);
            const bool projected = method == "staggered-projected";
            const bool soft = method == "penalty" || method == "staggered" || method == "staggered-position" ||
                              (projected && sc.singular);
            const double growth = std::max(1.0, (h / 0.01) * (h / 0.01));
            const double stated = 3.0 * growth * (projected ? sc.phi_projected : sc.phi_at_h001) +
                                  (soft ? 2.0 * std::atof(eps) * o.max_lambda : 0.0);
            EXPECT_LE(o.max_phi, stated) << name;
          } else {
            ++stopped;
          }
          char line[256];
          std::snprintf(line, sizeof line, "%-13s %-21s eps %-5s h %-5s %s %.2g\n", sc.name, m, eps, st.h,
                        o.warned ? "warned " : o.ok ? "ok     " : "stopped", o.ok ? o.max_phi : o.steps);
          table += line;
        }
      }
    }
  }
  std::printf("%s%d finished (%d of them ok_with_warnings), %d stopped with a diagnosis\n",
              table.c_str(), finished, warned, stopped);
  EXPECT_EQ(finished + stopped, 189);
}

// The known limits (METHOD.md sections 0 and 1), each reported as unstable, not run into garbage.
TEST(Extremes, KnownLimitsAreReported) {
  const std::string pendulum = "--scene " + source_path("scenes/pendulum.pbtxt") + " --step 0.01 --end-time 10";
  struct Limit {
    const char* name;
    std::string args;
    const char* diagnosis;
  } limits[] = {
      {"position-below-2h4", pendulum + " --constraint-solver staggered-position --eps 1e-8 --max-passes 1", "diverged (unstable)"},
      {"penalty-small-eps", pendulum + " --constraint-solver penalty --eps 1e-8 --max-passes 1", "diverged (unstable)"},
      {"baumgarte-one-pass-pred1", pendulum + " --constraint-solver baumgarte --gamma 10 --max-passes 1 --predictor 1",
       "diverged (unstable)"},
      {"baumgarte-dependent-rows", "--scene " + source_path("scenes/pendulum_redundant.pbtxt") + " --constraint-solver baumgarte",
       "plain Cholesky"},
      {"penalty-eps-zero", pendulum + " --constraint-solver penalty --eps 0", "needs eps > 0"},
      // A stiff spring (k = 1e6 N/m, m = 1 kg): the passes evaluate its force at the pass point and
      // converge only for h^2 k / (4 m) < 1; at h = 0.01 (25) the run stops at the first step.
      {"stiff-spring-large-step", "--scene " + source_path("scenes/stiff_spring.pbtxt") + " --step 0.01",
       "diverged (unstable)"},
  };
  for (const auto& l : limits) {
    const Outcome o = run_case(std::string("limit-") + l.name, l.args);
    EXPECT_FALSE(o.ok) << l.name;
    EXPECT_NE(o.status.find(l.diagnosis), std::string::npos) << l.name << ": " << o.status;
  }
}

// The stiff spring below that limit: h = 1e-3 (h^2 k / 4m = 0.25) runs 2 s accurately.
TEST(Extremes, StiffSpringBelowTheLimit) {
  const Outcome o = run_case("stiff-ok", "--scene " + source_path("scenes/stiff_spring.pbtxt") + " --step 0.001");
  EXPECT_TRUE(o.ok) << o.status;
  EXPECT_EQ(o.steps, 2000.0);
  EXPECT_LE(o.max_phi, 1e-5);  // measured 4.5e-6
}

// A long horizon: 1,000 s of the pendulum (100,000 steps). The literal scheme keeps T18's bounds
// over ten times T18's horizon (energy 6e-3, Phi 6e-4: no growth). The projected scheme holds Phi at
// 1e-12; its energy drift grows slowly (measured 9.1e-3 at 100 s, 4.8e-2 at 1,000 s: docs/limits.md),
// bounded here by 1% of the pendulum's energy scale m g L = 9.81 J.
TEST(Extremes, PendulumThousandSeconds) {
  const std::string base = "--scene " + source_path("scenes/pendulum.pbtxt") +
                           " --step 0.01 --end-time 1000 --eps 1e-8 --tol 1e-10 --max-passes 30 --output-interval 10";
  const std::string out1 = fresh_dir("long-literal"), out2 = fresh_dir("long-projected");
  ASSERT_EQ(run_command(bin_path("coordinator") + " --no-plot --transport direct --out " + out1 + " " + base).exit_code, 0);
  ASSERT_EQ(run_command(bin_path("coordinator") + " --no-plot --transport direct --out " + out2 + " " + base +
                        " --constraint-solver staggered-projected").exit_code, 0);
  const Summary literal(out1 + "/summary.json"), projected(out2 + "/summary.json");
  EXPECT_EQ(literal.number("steps"), 100000.0);
  EXPECT_LE(literal.number("max_energy_drift"), 6e-3);
  EXPECT_LE(literal.number("max_constraint_violation"), 6e-4);  // 4.90e-4 at 10 s: no growth
  EXPECT_LE(projected.number("max_energy_drift"), 0.0981);
  EXPECT_LE(projected.number("max_constraint_violation"), 2e-12);
}

}  // namespace
}  // namespace stagger::test
