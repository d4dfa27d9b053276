// Issue 10, first form of --rtol: error-controlled steps through the real processes. Each step's local
// error is estimated from the predictor, a step over the tolerance is rolled back in both modules and
// retaken smaller, and the rows come at the output times by Hermite interpolation. Figures measured on
// the pendulum (10 s, staggered, eps 0, pass tolerance 1e-12) against tests/reference/ref_pendulum.csv:
//   rtol 1e-3: 788 steps, error 1.9e-3;  1e-5: 7210 steps, 1.9e-5;  1e-7: 71932 steps, 4.1e-7.
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>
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
  };
  for (const Refusal& r : refusals) {
    const CommandResult got = run_coordinator(r.args, dir + "/x");
    EXPECT_NE(got.exit_code, 0) << r.args;
    EXPECT_NE(got.output.find(r.says), std::string::npos) << r.args << ": " << got.output;
  }
  std::filesystem::remove_all(dir);
}

// The times of the rows whose "events" column names an event, in order.
std::vector<double> event_times(const std::string& csv) {
  std::ifstream in(csv);
  std::string line, cell;
  std::getline(in, line);
  std::stringstream header(line);
  int column = -1;
  for (int i = 0; std::getline(header, cell, ','); ++i) {
    if (cell == "events") column = i;
  }
  std::vector<double> out;
  while (std::getline(in, line)) {
    std::stringstream row(line);
    std::vector<std::string> cells;
    while (std::getline(row, cell, ',')) cells.push_back(cell);
    if (column >= 0 && column < static_cast<int>(cells.size()) && !cells[static_cast<std::size_t>(column)].empty()) {
      out.push_back(std::strtod(cells[0].c_str(), nullptr));
    }
  }
  return out;
}

// With rtol alone, eps, tol and max_passes follow the tolerance: the crank runs at eps = 1.5e-10 and
// reaches 2.3e-4 at rtol 1e-6 (its scene's eps 1e-6 capped it at 2.2e-4 after 1 s; measured); the
// redundant pendulum (S singular) the same way. What the user gives stays.
TEST(ErrorControl, EpsAndTolFollowTheTolerance) {
  const std::string dir = fresh_dir("rtol-choice");
  const std::string crank = "--scene " + source_path("scenes/slider_crank.pbtxt") + " --reference " +
                            source_path("tests/reference/ref_slider_crank.csv") + " --transport direct";
  ASSERT_EQ(run_coordinator(crank + " --rtol 1e-6", dir + "/auto").exit_code, 0);
  const Summary a(dir + "/auto/summary.json");
  EXPECT_GT(a.number("eps"), 1e-11);  // rtol (h0/2)^2 sigma_max(S): 1.48e-10
  EXPECT_LT(a.number("eps"), 1e-9);
  EXPECT_NEAR(a.number("tol"), 1e-9, 1e-24);
  EXPECT_EQ(a.number("max_passes"), 30);
  EXPECT_EQ(a.text("eps_choice").rfind("rtol: S is regular at t0", 0), 0u) << a.text("eps_choice");
  EXPECT_LT(a.number("trajectory_error_max"), 1e-3);  // measured 2.35e-4 (theta reaches 78 rad)
  EXPECT_EQ(a.text("status"), "ok");

  ASSERT_EQ(run_coordinator(crank + " --rtol 1e-6 --eps 1e-6 --tol 1e-8 --end-time 1", dir + "/given").exit_code, 0);
  const Summary g(dir + "/given/summary.json");
  EXPECT_EQ(g.number("eps"), 1e-6);
  EXPECT_EQ(g.number("tol"), 1e-8);
  EXPECT_EQ(g.text("eps_choice"), "given");
  EXPECT_EQ(g.text("tol_choice"), "given");

  const std::string redundant = "--scene " + source_path("scenes/pendulum_redundant.pbtxt") + " --transport direct --end-time 2";
  ASSERT_EQ(run_coordinator(redundant + " --rtol 1e-6", dir + "/redundant").exit_code, 0);
  const Summary r(dir + "/redundant/summary.json");
  EXPECT_GT(r.number("eps"), 0.0);
  EXPECT_LT(r.number("eps"), 1e-9);  // rtol (h0/2)^2 sigma_max(S): 2e-10
  EXPECT_EQ(r.text("eps_choice").rfind("rtol: S is singular at t0", 0), 0u) << r.text("eps_choice");
  EXPECT_LT(r.number("max_constraint_violation"), 1e-4);  // measured 2.1e-6 over 10 s
  std::filesystem::remove_all(dir);
}

// The crank at rtol 1e-8: 313192 steps, 4 rejected, error 2.9e-6 (measured). Estimated from the
// predictor, the error read the trapezoid's undamped oscillation of a as error and the steps fell to
// 2e-8 s (51 million steps); the divided differences of v do not.
TEST(ErrorControl, TightToleranceOnTheCrankDoesNotCollapseTheSteps) {
  const std::string out = fresh_dir("rtol-crank-tight");
  const CommandResult r = run_coordinator("--scene " + source_path("scenes/slider_crank.pbtxt") + " --reference " +
                                              source_path("tests/reference/ref_slider_crank.csv") +
                                              " --transport direct --rtol 1e-8",
                                          out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_LT(s.number("steps"), 1e6);
  EXPECT_GT(s.number("h_min_used"), 1e-6);
  EXPECT_LT(s.number("trajectory_error_max"), 3e-5);
  std::filesystem::remove_all(out);
}

// Events inside the step: three-link A's three locks land at the same times whatever the first step
// (the crossing located by the cubic Hermite of q and the step cut there, to rtol max(1 s, t)), and
// each lock restarts the step's state (plastic impact), so the steps do not collapse after it
// (before the restart: 459285 steps at rtol 1e-4 with eps 1e-6, or h = 2e-12 for good with eps 0).
TEST(ErrorControl, EventsAreLocatedInsideTheStep) {
  const std::string dir = fresh_dir("rtol-events");
  const std::string scene = "--scene " + source_path("scenes/three_link_deploy_a.pbtxt") + " --transport direct --rtol 1e-6";
  std::vector<std::vector<double>> times;
  for (const char* h : {"0.01", "0.001", "0.0137"}) {
    const std::string out = dir + "/" + h;
    const CommandResult r = run_coordinator(scene + " --step " + h, out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const Summary s(out + "/summary.json");
    EXPECT_LT(s.number("steps"), 5000) << h;  // measured 2153
    EXPECT_GE(s.number("event_retakes"), 3) << h;
    times.push_back(event_times(out + "/trajectory.csv"));
    ASSERT_EQ(times.back().size(), 3u) << h;
  }
  // Measured at rtol 1e-8: 0.3672560, 0.7338475, 1.2088235 s; the same with IDA-GGL to 3e-7 s.
  const double expected[] = {0.3672560, 0.7338475, 1.2088235};
  for (const auto& run : times) {
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(run[static_cast<std::size_t>(i)], expected[i], 2e-5) << i;
  }
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(times[0][static_cast<std::size_t>(i)], times[1][static_cast<std::size_t>(i)], 1e-5) << i;
  std::filesystem::remove_all(dir);
}

// A motion the steps cannot resolve stops and says where, instead of crawling: three-link B at eps 0,
// whose lock rows are tangent to the pins at the straight configuration (S singular there).
TEST(ErrorControl, UnresolvedMotionStopsAndSaysWhere) {
  const std::string out = fresh_dir("rtol-stall");
  const CommandResult r = run_coordinator("--scene " + source_path("scenes/three_link_deploy_b.pbtxt") +
                                              " --transport direct --rtol 1e-6 --eps 0",
                                          out);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  const std::string status = Summary(out + "/summary.json").text("status");
  EXPECT_EQ(status.rfind("solver_failed: 100000 steps (the last of ", 0), 0u) << status;
  EXPECT_NE(status.find("without reaching the next output time 0.37 s"), std::string::npos) << status;
  EXPECT_NE(status.find("t = 0.367"), std::string::npos) << status;
  // A given eps that lets the rows drift past the tolerance (the pendulum at eps 1e-2: max |Phi| = 0.138,
  // measured) is not "ok" either.
  const std::string drift = fresh_dir("rtol-drift");
  const CommandResult d = run_coordinator("--scene " + source_path("scenes/pendulum.pbtxt") +
                                              " --transport direct --rtol 1e-4 --eps 1e-2 --end-time 2",
                                          drift);
  EXPECT_EQ(d.exit_code, 3) << d.output;
  const std::string warned = Summary(drift + "/summary.json").text("status");
  EXPECT_EQ(warned.rfind("ok_with_warnings: max |Phi| = 0.138 exceeds 100 (atol + rtol) = 0.02", 0), 0u) << warned;
  std::filesystem::remove_all(out);
  std::filesystem::remove_all(drift);
}

// Dense output and the controller on a motion whose steps have no error: a free particle under gravity
// (the trapezoid is exact for constant a, the divided differences of v read 0). The controller grows
// h by its limit 5 per step (0.003, 0.015, 0.075, 0.375 s, then the rest to T = 2 s: 5 steps), and the
// rows at every 0.01 s, between the steps, are the parabola to rounding: the cubic Hermite is exact
// for polynomials up to degree 3.
TEST(ErrorControl, DenseOutputBetweenLongStepsIsExactOnAParabola) {
  const std::string dir = fresh_dir("rtol-dense");
  const std::string scene = dir + "/free_fall.pbtxt";
  {
    std::ofstream out(scene);
    out << "name: \"free_fall\"\n"
           "bodies { name: \"ball\" particle { mass: 2.0 } coordinate_names: [\"x\", \"y\"] velocity_names: [\"vx\", \"vy\"]\n"
           "  initial_position: [0.5, 0.0] initial_velocity: [1.0, 5.0] }\n"
           "forces { name: \"gravity\" gravity { g { x: 0 y: -9.81 } } }\n"
           "solver { step: 0.003 end_time: 2.0 output_interval: 0.01 }\n";
  }
  const CommandResult r = run_coordinator("--scene " + scene + " --transport direct --rtol 1e-6", dir + "/out");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Summary s(dir + "/out/summary.json");
  EXPECT_EQ(s.number("steps"), 5);
  EXPECT_EQ(s.number("rejected_steps"), 0);
  EXPECT_NEAR(s.number("h_max_used"), 2.0 - 0.003 * (1 + 5 + 25 + 125), 1e-12);
  const Csv c(dir + "/out/trajectory.csv");
  ASSERT_EQ(c.rows(), 201u);
  for (std::size_t i = 0; i < c.rows(); ++i) {
    const double t = c.at(i, "t");
    EXPECT_NEAR(t, 0.01 * static_cast<double>(i), 1e-12);
    EXPECT_NEAR(c.at(i, "x"), 0.5 + t, 1e-13) << t;
    EXPECT_NEAR(c.at(i, "y"), 5.0 * t - 4.905 * t * t, 1e-13) << t;
    EXPECT_NEAR(c.at(i, "vy"), 5.0 - 9.81 * t, 1e-13) << t;
  }
  std::filesystem::remove_all(dir);
}

// Local extrapolation (--rtol with --extrapolate L, docs/method.md 5.10): every step taken in 2, 4, ..., 2L
// substeps from the same state, combined by the Aitken-Neville tableau, projected onto the rows, both modules
// restarted from it. Reference: tests/reference/ref_pendulum.csv (DOP853 at 1e-13), the scene's other settings,
// eps and tol chosen from rtol. Measured at rtol 1e-4, 1e-6, 1e-8: L = 2 164, 750, 3502 steps, error 6.0e-6,
// 7.6e-8, 4.5e-10; L = 3 84, 201, 503 steps, error 1.3e-5, 9.0e-8, 7.9e-10 (its rows' error controlled too); max
// |Phi| below 1e-12. The plain
// controlled trapezoid at 1e-8: 227446 steps for 1.5e-7.
TEST(ErrorControl, LocalExtrapolationIsOfHigherOrderAndFollowsTheTolerance) {
  const std::string dir = fresh_dir("rtol-local-extrapolation");
  const std::string scene = "--scene " + source_path("scenes/pendulum.pbtxt") + " --reference " +
                            source_path("tests/reference/ref_pendulum.csv") + " --transport direct";
  double steps_at_1e8[5] = {};
  for (int levels : {2, 3}) {
    double previous_err = 1.0, previous_steps = 0.0;
    // Two decades of rtol multiply the steps by 100^(1/(2L - 1)), the estimate being of order 2L - 1: 4.6 for
    // L = 2 (measured 4.57x, 4.67x), 2.5 for L = 3 (2.39x, 2.50x); the second-order trapezoid needs 10x.
    const double growth = std::pow(100.0, 1.0 / (2.0 * levels - 1.0));
    for (const char* rtol : {"1e-4", "1e-6", "1e-8"}) {
      const std::string out = dir + "/" + std::to_string(levels) + "-" + rtol;
      const CommandResult r = run_coordinator(scene + " --rtol " + rtol + " --extrapolate " + std::to_string(levels), out);
      ASSERT_EQ(r.exit_code, 0) << levels << " " << rtol << ": " << r.output;
      const Summary s(out + "/summary.json");
      EXPECT_EQ(s.text("status"), "ok") << levels << " " << rtol;
      EXPECT_EQ(s.text("extrapolation"), "local-" + std::to_string(levels)) << rtol;
      const double err = s.number("trajectory_error_max"), steps = s.number("steps");
      EXPECT_LT(err, 100.0 * std::atof(rtol)) << levels << " " << rtol;
      // Each step ends on the rows (the projection): max |Phi| at rounding level, 1e4 ulps of the 1 m rod.
      EXPECT_LE(s.number("max_constraint_violation"), 1e-11) << levels << " " << rtol;
      EXPECT_EQ(Csv(out + "/trajectory.csv").rows(), 1001u) << levels << " " << rtol;
      if (previous_steps > 0.0) {
        // The error falls by 25x or more per two decades (measured 79x, 170x; 144x, 114x).
        EXPECT_LT(err, previous_err / 25.0) << levels << " " << rtol;
        EXPECT_LT(steps, 1.4 * growth * previous_steps) << levels << " " << rtol;
        EXPECT_GT(steps, 0.7 * growth * previous_steps) << levels << " " << rtol;
      }
      previous_err = err;
      previous_steps = steps;
    }
    steps_at_1e8[levels] = previous_steps;
  }
  // Order 6 against order 4 at 1e-8: 503 steps against 3502 (each of 12 substeps against 6).
  EXPECT_LT(steps_at_1e8[3], steps_at_1e8[2] / 5.0);
  // The plain controlled trapezoid at the same tolerance needs about 65x the steps of L = 2.
  const CommandResult plain = run_coordinator(scene + " --rtol 1e-8", dir + "/plain");
  ASSERT_EQ(plain.exit_code, 0) << plain.output;
  EXPECT_GT(Summary(dir + "/plain/summary.json").number("steps"), 20.0 * steps_at_1e8[2]);
  std::filesystem::remove_all(dir);
}

// The rows between the steps of local extrapolation come from the quintic Hermite (q, v and a at both ends), and
// their error is controlled with the step's (Run::dense_error). The pendulum at L = 3, rtol 1e-8 takes steps of up
// to 0.036 s for rows every 0.01 s: error 7.9e-10 (with the cubic of q and v, tried at 1e-10: 1.8e-6). Three-link
// A at 1e-8, steps up to 0.55 s: 2.4e-8 (without the control of the rows' error, 3.0e-6: its springs' fast motion
// between long steps).
TEST(ErrorControl, LocalExtrapolationRowsBetweenTheStepsAreOfTheStepsOrder) {
  const std::string dir = fresh_dir("rtol-local-dense");
  for (const std::string scene : {"pendulum", "three_link_deploy_a"}) {
    const CommandResult r = run_coordinator("--scene " + source_path("scenes/" + scene + ".pbtxt") + " --reference " +
                                                source_path("tests/reference/ref_" + scene + ".csv") +
                                                " --transport direct --rtol 1e-8 --extrapolate 3",
                                            dir + "/" + scene);
    ASSERT_EQ(r.exit_code, 0) << scene << ": " << r.output;
    const Summary s(dir + "/" + scene + "/summary.json");
    EXPECT_GT(s.number("h_max_used"), 0.03) << scene;  // three rows or more inside a step
    EXPECT_LT(s.number("trajectory_error_max"), scene == "pendulum" ? 1e-8 : 1e-7) << scene;
  }
  std::filesystem::remove_all(dir);
}

TEST(ErrorControl, LocalExtrapolationHoldsANonholonomicRowAndIsTheSameOverEveryTransport) {
  // The knife edge (METHOD.md 3b, tests/reference/ref_knife_edge.csv) at rtol 1e-6: measured error 1.5e-8 with
  // local extrapolation (396 steps) against 3.6e-5 plain (8213 steps); bound 1e-6 = rtol.
  const std::string dir = fresh_dir("rtol-local-transports");
  const std::string knife = "--scene " + source_path("scenes/knife_edge.pbtxt") + " --reference " +
                            source_path("tests/reference/ref_knife_edge.csv") + " --transport direct --rtol 1e-6";
  ASSERT_EQ(run_coordinator(knife + " --extrapolate 2", dir + "/knife").exit_code, 0);
  const Summary k(dir + "/knife/summary.json");
  EXPECT_EQ(k.text("status"), "ok");
  EXPECT_LT(k.number("trajectory_error_max"), 1e-6);
  // The crank over 2 s at rtol 1e-4 (68 steps, 2 rejected: the restart after a rejection is exercised) gives the
  // same bits in-process, over ipc with and without the pass link, and over tcp.
  // Three levels (rtol 1e-6: 32 steps, 2 rejected; between its sequences both modules restart) the same.
  for (const std::string levels : {"2 --rtol 1e-4", "3 --rtol 1e-6"}) {
    const std::string crank = "--scene " + source_path("scenes/slider_crank.pbtxt") + " --end-time 2 --extrapolate " + levels;
    const std::string base = dir + "/" + levels.substr(0, 1);
    ASSERT_EQ(run_coordinator(crank + " --transport direct", base + "direct").exit_code, 0) << levels;
    const Summary d(base + "direct/summary.json");
    EXPECT_GT(d.number("rejected_steps"), 0) << levels << ": no step was rejected: the restart after a rejection was not exercised";
    const std::string direct = slurp(base + "direct/trajectory.csv");
    const std::vector<std::string> transports = levels[0] == '2' ? std::vector<std::string>{"ipc", "ipc --pass-link off", "tcp"}
                                                                 : std::vector<std::string>{"ipc", "shm"};
    for (const std::string& transport : transports) {
      const std::string out = base + "t" + std::to_string(transport.size());
      const CommandResult r = run_coordinator(crank + " --transport " + transport, out);
      ASSERT_EQ(r.exit_code, 0) << levels << " " << transport << ": " << r.output;
      EXPECT_EQ(Summary(out + "/summary.json").number("steps"), d.number("steps")) << levels << " " << transport;
      EXPECT_TRUE(slurp(out + "/trajectory.csv") == direct) << levels << " " << transport << ": not the in-process run's bits";
    }
  }
  std::filesystem::remove_all(dir);
}

// Local extrapolation with events (docs/method.md 5.10): three-link A's three locks located on the combined step's
// Hermite and the step cut there, as in a plain run; at each, the coordinator applies the plastic impact to the
// combined state and restarts both modules with the lock's rows (Init.events_fired). Measured at rtol 1e-6, L = 3:
// 37 steps (6 event retakes), the locks at the times below to 9.1e-7 s, error 2.8e-6 against
// tests/reference/ref_three_link_deploy_a.csv (IDA-GGL at 1e-12; plain --rtol 1e-6: 3.5e-6); over ipc the same bits.
TEST(ErrorControl, LocalExtrapolationLocatesTheEventsAndRestartsAtThem) {
  const std::string dir = fresh_dir("rtol-local-events");
  const std::string scene = "--scene " + source_path("scenes/three_link_deploy_a.pbtxt") + " --reference " +
                            source_path("tests/reference/ref_three_link_deploy_a.csv") + " --rtol 1e-6 --extrapolate 3";
  const CommandResult r = run_coordinator(scene + " --transport direct", dir + "/direct");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Summary s(dir + "/direct/summary.json");
  EXPECT_EQ(s.text("status"), "ok");
  EXPECT_EQ(s.text("extrapolation"), "local-3");
  EXPECT_GE(s.number("event_retakes"), 3);
  EXPECT_LT(s.number("trajectory_error_max"), 3e-5);
  const std::vector<double> times = event_times(dir + "/direct/trajectory.csv");
  ASSERT_EQ(times.size(), 3u);
  const double expected[] = {0.3672560, 0.7338475, 1.2088235};  // as in EventsAreLocatedInsideTheStep
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(times[static_cast<std::size_t>(i)], expected[i], 2e-5) << i;
  ASSERT_EQ(run_coordinator(scene + " --transport ipc", dir + "/ipc").exit_code, 0);
  EXPECT_TRUE(slurp(dir + "/ipc/trajectory.csv") == slurp(dir + "/direct/trajectory.csv")) << "ipc: not the in-process run's bits";
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace stagger::test
