// Issue 13: spatial scenes through the real coordinator and its module processes. References:
//  - the heavy top's steady precession in closed form (scenes/heavy_top.pbtxt: Omega from
//    A cos(theta) Omega^2 - C omega_3 Omega + m g l = 0, recomputed here from the scene's parameters);
//  - for the spatial double pendulum, an independent integration of the same model: classical RK4 at 1e-4 s on
//    the index-1 ODE qd = N(q) v (Model::coordinate_rate: de/dt = e (0, w) / 2 on the quaternions, in R^7),
//    vd = a(q, v) (scene_model::consistent_initial_state at every stage): another integrator, the quaternion
//    integrated as a vector of R^4 instead of on the rotation group, no multipliers, eps or passes;
//  - Bricard's linkage: energy conservation (conservative scene) and its known mobility (rank of B 29 of 30).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/model.hpp"
#include "test_support.hpp"

namespace stagger::test {
namespace {

using Eigen::VectorXd;

const double kPi = std::acos(-1.0);

// The top of scenes/heavy_top.pbtxt (its comment): m, l, A_c, C, g, theta, omega_3.
constexpr double kMass = 1.0, kArm = 0.5, kTransverse = 0.04, kAxial = 0.06, kG = 9.81, kSpin = 50.0;
const double kTilt = kPi / 6.0;

double precession_rate() {
  const double A = kTransverse + kMass * kArm * kArm;
  const double a = A * std::cos(kTilt), b = -kAxial * kSpin, c = kMass * kG * kArm;
  return (-b - std::sqrt(b * b - 4 * a * c)) / (2 * a);  // the slow root
}

struct TopRun {
  double azimuth_error = 0.0;  // |phi(T) - Omega T| of the symmetry axis at the last row (rad)
  double tilt_error = 0.0;     // max |theta(t) - theta_0| over the rows (rad)
  double norm_error = 0.0;     // max ||e| - 1| over the rows
  double end_time = 0.0;
  std::string status;
  double energy_drift = 0.0, energy0 = 0.0, max_violation = 0.0;
  std::string out;
};

TopRun run_top(const std::string& name, const std::string& args) {
  TopRun run;
  run.out = fresh_dir(name);
  const CommandResult r = run_coordinator("--no-report --scene " + source_path("scenes/heavy_top.pbtxt") + " " + args, run.out);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  const Summary s(run.out + "/summary.json");
  run.status = s.text("status");
  run.energy_drift = s.number("max_energy_drift");
  run.max_violation = s.number("max_constraint_violation");
  const Csv c(run.out + "/trajectory.csv");
  run.energy0 = c.at(0, "energy");
  for (std::size_t row = 0; row < c.rows(); ++row) {
    const Eigen::Quaterniond e(c.at(row, "top.e0"), c.at(row, "top.e1"), c.at(row, "top.e2"), c.at(row, "top.e3"));
    run.norm_error = std::max(run.norm_error, std::abs(e.norm() - 1.0));
    const Eigen::Vector3d axis = e.normalized().toRotationMatrix().col(2);
    run.tilt_error = std::max(run.tilt_error, std::abs(std::acos(axis.z()) - kTilt));
    run.end_time = c.at(row, "t");
    const double d = std::atan2(axis.y(), axis.x()) - precession_rate() * run.end_time;
    run.azimuth_error = std::abs(std::remainder(d, 2 * kPi));
  }
  return run;
}

TEST(HeavyTop, TheSceneIsInSteadyPrecession) {
  // Reference: the closed form. The scene's initial angular velocity and centre of mass velocity are the
  // steady precession's, (-Omega sin(theta), 0, omega_3) and Omega z x (l e_3), to their 16 digits.
  const scene_model::Model model(scene_model::load_scene_file(source_path("scenes/heavy_top.pbtxt")).description());
  const double omega = precession_rate();
  EXPECT_NEAR(omega, 1.954946242417307, 1e-14);
  const VectorXd v = model.initial_v();
  EXPECT_NEAR(v[1], omega * kArm * std::sin(kTilt), 1e-15);
  EXPECT_NEAR(v[3], -omega * std::sin(kTilt), 1e-15);
  EXPECT_NEAR(v[5], kSpin, 0.0);
  EXPECT_EQ(model.nq(), 7);
  EXPECT_EQ(model.n(), 6);
  EXPECT_EQ(model.m(), 3);
}

TEST(HeavyTop, PrecessesAtTheClosedFormRateOverTheRealProcesses) {
  // The shipped scene as it is (h = 1e-3, staggered-projected, 3.2 s, about one precession period) over ipc.
  // Measured: azimuth error 1.27e-3 rad (the trapezoid's O(h^2), see the next test), tilt 5.2e-5 rad.
  const TopRun run = run_top("top_ipc", "--transport ipc");
  EXPECT_EQ(run.status, "ok");
  EXPECT_NEAR(run.end_time, 3.2, 1e-12);
  EXPECT_LE(run.azimuth_error, 1.5e-3);
  EXPECT_LE(run.tilt_error, 6e-5);
  EXPECT_LE(run.norm_error, 1e-12) << "the quaternion left the unit sphere";
  EXPECT_LE(run.max_violation, 1e-12);
  std::printf("[ measured ] azimuth error %.3g rad, tilt %.3g rad, |Phi| %.3g, energy drift %.3g J of %.4g\n",
              run.azimuth_error, run.tilt_error, run.max_violation, run.energy_drift, run.energy0);
}

TEST(HeavyTop, ConvergesToTheClosedFormAtSecondOrder) {
  // The trapezoid (the rotation-group update included) is second order: halving h quarters the error.
  // Measured: 5.08e-3, 1.27e-3, 3.17e-4 rad at h = 2e-3, 1e-3, 5e-4 (ratios 4.00, 4.00).
  std::vector<double> errors;
  for (const char* h : {"0.002", "0.001", "0.0005"}) {
    errors.push_back(run_top(std::string("top_h") + h, std::string("--transport direct --step ") + h).azimuth_error);
  }
  for (std::size_t k = 1; k < errors.size(); ++k) {
    EXPECT_GE(errors[k - 1] / errors[k], 3.8) << "h/" << (1 << k);
    EXPECT_LE(errors[k - 1] / errors[k], 4.2) << "h/" << (1 << k);
  }
  EXPECT_LE(errors.back(), 3.5e-4);
}

TEST(HeavyTop, ErrorControlFollowsTheTolerance) {
  // --rtol: the error falls with the tolerance and stays within 100 x rtol of the closed form (relative to
  // the precessed angle Omega T); energy to 1e-8 relative at rtol 1e-8 (the target).
  // Measured: relative azimuth error 6.3e-6 at rtol 1e-6, 6.3e-8 at 1e-8; energy drift 3.4e-13 relative.
  const TopRun loose = run_top("top_r6", "--transport direct --rtol 1e-6");
  const TopRun tight = run_top("top_r8", "--transport direct --rtol 1e-8");
  const double angle = precession_rate() * 3.2;
  EXPECT_EQ(loose.status, "ok");
  EXPECT_EQ(tight.status, "ok");
  EXPECT_LE(loose.azimuth_error / angle, 100 * 1e-6);
  EXPECT_LE(tight.azimuth_error / angle, 100 * 1e-8);
  EXPECT_GE(loose.azimuth_error / tight.azimuth_error, 30.0) << "2 decades of rtol";
  EXPECT_LE(tight.energy_drift / tight.energy0, 1e-8);
  EXPECT_LE(tight.norm_error, 1e-12);
  std::printf("[ measured ] relative azimuth error %.3g (rtol 1e-6), %.3g (1e-8); energy drift %.3g relative\n",
              loose.azimuth_error / angle, tight.azimuth_error / angle, tight.energy_drift / tight.energy0);
}

TEST(HeavyTop, EveryTransportWritesTheSameTrajectory) {
  // q has 7 entries and v 6 per body on every link (Init, Predict, DynPoint, ConCommit, StepDone): the three
  // transports and the two pass loops write bit-identical trajectories.
  std::string first, direct_csv;
  for (const char* transport : {"direct", "ipc", "shm"}) {
    const std::string out = fresh_dir(std::string("top_tr_") + transport);
    if (direct_csv.empty()) direct_csv = out + "/trajectory.csv";
    const CommandResult r = run_coordinator("--no-report --scene " + source_path("scenes/heavy_top.pbtxt") +
                                                " --end-time 0.2 --transport " + transport, out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const std::string csv = slurp(out + "/trajectory.csv");
    ASSERT_GT(csv.size(), 1000u);
    if (first.empty()) first = csv;
    else EXPECT_EQ(csv, first) << transport << " differs from direct";
  }
  // Newton on the pass point moves its trial points by q (+) d and takes its residual by q1 (-) q0: the same
  // over the pass link as in the coordinator's loop, and the same trajectory as the fixed point to 1e-9 rad.
  std::vector<std::string> newton;
  for (const char* transport : {"direct", "ipc"}) {
    const std::string out = fresh_dir(std::string("top_newton_") + transport);
    const CommandResult r = run_coordinator("--no-report --scene " + source_path("scenes/heavy_top.pbtxt") +
                                                " --end-time 0.2 --iteration newton --transport " + transport, out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_EQ(Summary(out + "/summary.json").text("status"), "ok");
    newton.push_back(out + "/trajectory.csv");
  }
  EXPECT_EQ(slurp(newton[0]), slurp(newton[1]));
  const Csv fixed(direct_csv), by_newton(newton[0]);
  ASSERT_EQ(fixed.rows(), by_newton.rows());
  double largest = 0.0;
  for (std::size_t row = 0; row < fixed.rows(); ++row) {
    for (const char* e : {"top.e0", "top.e1", "top.e2", "top.e3"}) largest = std::max(largest, std::abs(fixed.at(row, e) - by_newton.at(row, e)));
  }
  EXPECT_LE(largest, 1e-9) << "Newton and the fixed point converge to the same step";
}

TEST(HeavyTop, ACheckpointResumesBitIdentically) {
  // Checkpoint.q and the dynamics module's state carry 7 coordinates and 6 velocities: stopping at 0.5 s and
  // resuming to 1 s over ipc writes the trajectory of the run that never stopped, byte for byte.
  const std::string cut = fresh_dir("top_checkpoint"), whole = fresh_dir("top_whole");
  const std::string scene = "--no-report --transport ipc --scene " + source_path("scenes/heavy_top.pbtxt");
  CommandResult r = run_coordinator(scene + " --end-time 0.5 --checkpoint-every 100", cut);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_command(bin_path("coordinator") + " --no-plot --no-report --resume " + cut + " --end-time 1.0");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_coordinator(scene + " --end-time 1.0", whole);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(slurp(cut + "/trajectory.csv"), slurp(whole + "/trajectory.csv"));
  EXPECT_EQ(Csv(cut + "/trajectory.csv").rows(), 101u);
}

// ---- the spatial double pendulum against RK4 ----

struct Rk4 {
  std::vector<VectorXd> q;  // every 0.01 s
  double max_abs_phi = 0.0;
};

Rk4 rk4_reference(const scene_model::Model& model, double end_time, int steps_per_interval) {
  constexpr double kInterval = 0.01;
  const double h = kInterval / steps_per_interval;
  const int nq = model.nq(), n = model.n();
  auto f = [&](const VectorXd& y) {
    VectorXd dy(nq + n);
    const VectorXd q = y.head(nq), v = y.tail(n);
    dy.head(nq) = model.coordinate_rate(q, v);
    dy.tail(n) = scene_model::consistent_initial_state(model, q, v, 0.0).a;
    return dy;
  };
  VectorXd y(nq + n);
  y << model.initial_q(), model.initial_v();
  Rk4 ref;
  ref.q.push_back(y.head(nq));
  const auto intervals = static_cast<int>(std::lround(end_time / kInterval));
  for (int k = 0; k < intervals; ++k) {
    for (int j = 0; j < steps_per_interval; ++j) {
      const VectorXd k1 = f(y), k2 = f(y + 0.5 * h * k1), k3 = f(y + 0.5 * h * k2), k4 = f(y + h * k3);
      y += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    ref.q.push_back(y.head(nq));
    ref.max_abs_phi = std::max(ref.max_abs_phi, model.phi(y.head(nq), y.tail(n), 0.0).cwiseAbs().maxCoeff());
  }
  return ref;
}

// A scene's run over ipc at its own h and at h/2 (direct) against RK4 (1e-4 s; its own error, against RK4 at
// 2e-4 s, below 1e-9): the largest error of the bodies' centres at every row of the first `end_time` s.
std::vector<double> errors_against_rk4(const std::string& scene_file, const std::vector<std::string>& coordinates,
                                       double end_time, const std::string& fine_step) {
  const std::string scene = source_path(scene_file);
  const scene_model::Model model(scene_model::load_scene_file(scene).description());
  const Rk4 ref = rk4_reference(model, end_time, 100), coarse = rk4_reference(model, end_time, 50);
  double ref_error = 0.0;
  for (std::size_t k = 0; k < ref.q.size(); ++k) ref_error = std::max(ref_error, (ref.q[k] - coarse.q[k]).cwiseAbs().maxCoeff() / 15);
  EXPECT_LE(ref_error, 1e-9);
  EXPECT_LE(ref.max_abs_phi, 1e-8);
  std::vector<double> errors;
  for (const std::string& args : {std::string("--transport ipc"), "--transport direct --step " + fine_step}) {
    const std::string out = fresh_dir(model.coordinate_names().front() + (errors.empty() ? "_ipc" : "_fine"));
    const CommandResult r = run_coordinator("--no-report --scene " + scene + " --end-time " + std::to_string(end_time) + " " + args, out);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    const Summary s(out + "/summary.json");
    EXPECT_EQ(s.text("status"), "ok");
    EXPECT_LE(s.number("max_constraint_violation"), 1e-12);
    const Csv c(out + "/trajectory.csv");
    EXPECT_EQ(c.rows(), ref.q.size());
    double error = 0.0;
    for (std::size_t row = 0; row < std::min(c.rows(), ref.q.size()); ++row) {
      for (const std::string& coordinate : coordinates) {
        const int j = c.column(coordinate) - 1;  // q follows t
        error = std::max(error, std::abs(c.at(row, coordinate) - ref.q[row][j]));
      }
    }
    errors.push_back(error);
    std::printf("[ measured ] %s %s: max error %.3g m, energy drift %.3g J\n", scene_file.c_str(), args.c_str(), error,
                s.number("max_energy_drift"));
  }
  return errors;
}

TEST(SpatialDoublePendulum, FollowsAnIndependentRk4Reference) {
  // 2 s; the error is the trapezoid's, O(h^2). Measured: 1.62e-5 and 4.26e-6 m (ratio 3.8), energy drift
  // 1.15e-3 and 3.1e-4 J.
  const std::vector<double> errors = errors_against_rk4("scenes/spatial_double_pendulum.pbtxt",
                                                        {"rod1.x", "rod1.y", "rod1.z", "rod2.x", "rod2.y", "rod2.z"}, 2.0, "0.0005");
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_LE(errors[0], 2e-5);
  EXPECT_GE(errors[0] / errors[1], 3.5);
  EXPECT_LE(errors[0] / errors[1], 4.5);
}

TEST(SpatialSliderCrank, FollowsAnIndependentRk4Reference) {
  // The closed loop of revolute, ball, universal and prismatic joints (17 independent rows, 1 degree of
  // freedom; the rod's inertia a full tensor), 2 s. Measured: 6.72e-6 and 1.81e-6 m (ratio 3.7), energy drift
  // 1.15e-5 and 3.3e-6 J of 0.895 J.
  const std::vector<double> errors = errors_against_rk4("scenes/spatial_slider_crank.pbtxt",
                                                        {"rod.x", "rod.y", "rod.z", "slider.x", "slider.y", "slider.z"}, 2.0, "0.0005");
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_LE(errors[0], 8e-6);
  EXPECT_GE(errors[0] / errors[1], 3.5);
  EXPECT_LE(errors[0] / errors[1], 4.5);
}

// ---- the flyball governor ----

// Its angular momentum about z from a trajectory row: sum of m (x vy - y vx) + (R(e) J w)_z over the bodies
// (every body's inertia diagonal in the scene: w is about the body axes).
double momentum_z(const Csv& c, std::size_t row) {
  const double arm = 0.5 * 0.5 / 12.0;
  const struct {
    const char* name;
    double m, J[3];
  } bodies[] = {{"spindle", 1.0, {0.1, 0.1, 0.005}}, {"arm1", 1.0, {arm, arm, 1e-4}}, {"arm2", 1.0, {arm, arm, 1e-4}},
                {"collar", 0.2, {2e-4, 2e-4, 3e-4}}};
  double L = 0.0;
  for (const auto& b : bodies) {
    const std::string n = b.name;
    const Eigen::Quaterniond e(c.at(row, n + ".e0"), c.at(row, n + ".e1"), c.at(row, n + ".e2"), c.at(row, n + ".e3"));
    const Eigen::Vector3d w(c.at(row, n + ".w1"), c.at(row, n + ".w2"), c.at(row, n + ".w3"));
    const Eigen::Vector3d spin = e.toRotationMatrix() * Eigen::Vector3d(b.J[0] * w[0], b.J[1] * w[1], b.J[2] * w[2]);
    L += b.m * (c.at(row, n + ".x") * c.at(row, n + ".vy") - c.at(row, n + ".y") * c.at(row, n + ".vx")) + spin.z();
  }
  return L;
}

TEST(FlyballGovernor, KeepsItsAngularMomentumAboutTheSpindle) {
  // No outside moment about z: L_z is conserved while the damper dissipates (the stiff spring, k h^2/(4 m)
  // = 0.6 at h = 5e-4 for the 0.2 kg collar). Over ipc at the scene's h; L_z(0) = 0.8873 kg m^2/s written out
  // from the scene (every body turning at 10 rad/s). Measured: max |L_z - L_z(0)| 1.0e-6 (1.1e-6 relative;
  // 4.3e-6 at h = 1e-3, 1.7e-7 at 2.5e-4); the collar's end state against h/8: 2.7e-5 and 6.3e-6 m at
  // h = 1e-3 and 5e-4 (ratio 4.2).
  const std::string scene = source_path("scenes/flyball_governor.pbtxt");
  std::vector<std::vector<double>> ends;
  for (const char* h : {"0.0005", "0.001", "0.000125"}) {
    const std::string out = fresh_dir(std::string("flyball_") + h);
    const std::string transport = std::string(h) == "0.0005" ? "ipc" : "direct";
    const CommandResult r = run_coordinator("--no-report --scene " + scene + " --transport " + transport + " --step " + h, out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const Summary s(out + "/summary.json");
    EXPECT_EQ(s.text("status"), "ok");
    EXPECT_EQ(s.number("constraint_rank"), 22.0);
    EXPECT_LE(s.number("max_constraint_violation"), 1e-12);
    const Csv c(out + "/trajectory.csv");
    const double L0 = momentum_z(c, 0);
    if (ends.empty()) {
      // Spindle J_zz w; each arm m r^2 w (r = 0.25 sin 45 deg) and its own spin about z, (J_t sin^2 45 + J_a cos^2 45) w;
      // the collar J_zz w.
      const double arm_t = 0.5 * 0.5 / 12.0;
      EXPECT_NEAR(L0, 10.0 * (0.005 + 2 * (0.03125 + 0.5 * arm_t + 0.5 * 1e-4) + 3e-4), 1e-13);
      double worst = 0.0;
      for (std::size_t row = 0; row < c.rows(); ++row) worst = std::max(worst, std::abs(momentum_z(c, row) - L0));
      EXPECT_LE(worst / L0, 2e-6);
      EXPECT_GE(c.at(c.rows() - 1, "collar.z") - 0.5, 0.005) << "the arms flew out and lifted the collar";
    }
    const std::size_t last = c.rows() - 1;
    ends.push_back({c.at(last, "collar.z"), c.at(last, "arm1.x"), c.at(last, "arm1.y"), c.at(last, "arm1.z")});
  }
  auto distance = [&](int i) {
    double d = 0.0;
    for (std::size_t k = 0; k < ends[0].size(); ++k) d = std::max(d, std::abs(ends[static_cast<std::size_t>(i)][k] - ends[2][k]));
    return d;
  };
  EXPECT_GE(distance(1) / distance(0), 3.5);
  EXPECT_LE(distance(0), 1e-5);
}

// ---- Bricard's linkage ----

TEST(Bricard, MovesWithItsOneDegreeOfFreedomAndKeepsItsEnergy) {
  // 10 s at the scene's h = 1e-3, staggered-projected: B has rank 29 of 30 rows (the summary names it), the
  // loop moves (its third rod travels more than 1 m), |Phi| stays at rounding, energy is bounded.
  // Measured: |Phi| 9.0e-13, energy drift 1.04e-3 J of 29.43 (3.5e-5 relative), 10,000 steps.
  const std::string out = fresh_dir("bricard");
  const CommandResult r = run_coordinator("--no-report --transport direct --scene " + source_path("scenes/bricard.pbtxt"), out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_EQ(s.text("status"), "ok");
  EXPECT_EQ(s.number("constraint_rank"), 29.0);
  EXPECT_EQ(s.number("m"), 30.0);
  EXPECT_LE(s.number("max_constraint_violation"), 1e-10);
  const Csv c(out + "/trajectory.csv");
  const double e0 = c.at(0, "energy");
  EXPECT_NEAR(e0, 9.81 * 3.0, 1e-12) << "m g y of the five centres: 0 + 0.5 + 1 + 1 + 0.5";
  EXPECT_LE(s.number("max_energy_drift") / e0, 5e-5);
  double travel = 0.0;
  for (std::size_t row = 0; row < c.rows(); ++row) {
    travel = std::max(travel, std::hypot(c.at(row, "rod3.x") - 1.0, c.at(row, "rod3.y") - 1.0, c.at(row, "rod3.z") - 0.5));
  }
  EXPECT_GE(travel, 1.0);
}

TEST(Bricard, TheBaumgarteSolversFailNamingTheDependentRows) {
  // Without eps the Schur complement S of a rank-deficient B is singular: both Baumgarte forms stop with the
  // diagnosis (as they must; docs/method.md 5), nothing is reported "ok".
  for (const char* method : {"baumgarte", "baumgarte2"}) {
    const std::string out = fresh_dir(std::string("bricard_") + method);
    const CommandResult r = run_coordinator("--no-report --transport direct --end-time 0.1 --constraint-solver " +
                                                std::string(method) + " --scene " + source_path("scenes/bricard.pbtxt"), out);
    EXPECT_NE(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("dependent rows"), std::string::npos) << r.output;
  }
}

TEST(Chain3d, GeneratedChainIsConsistentAndConverges) {
  // chain3d:N: 7N coordinates, 6N velocities, 3N rows, consistent at the start (the run accepts it), one pass
  // per step at its h = min(1e-3, 0.1/N) (measured at N = 10, 100 and 1,000: 2.0, 2.8, 1.0 passes).
  for (int links : {10, 1000}) {
    const scene_model::Model model(scene_model::load_scene_file("chain3d:" + std::to_string(links)).description());
    EXPECT_EQ(model.nq(), 7 * links);
    EXPECT_EQ(model.n(), 6 * links);
    EXPECT_EQ(model.m(), 3 * links);
    const std::string out = fresh_dir("chain3d_" + std::to_string(links));
    const CommandResult r = run_coordinator("--no-report --transport direct --scene chain3d:" + std::to_string(links), out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const Summary s(out + "/summary.json");
    EXPECT_EQ(s.text("status"), "ok");
    EXPECT_EQ(s.number("nonconverged_steps"), 0.0);
    EXPECT_LE(s.number("passes_max"), 3.0);
    EXPECT_LE(s.number("max_constraint_violation"), 1e-7);
  }
}

// The axle on a moving track in spatial elements (scenes/spatial_axle_moving_track.pbtxt) against the planar
// scene's reference (tests/reference/ref_axle_moving_track.csv: RK4 at 1e-4 s on the planar model, another set
// of elements, another integrator; its error <= 1e-9, tests/integration/axle_moving_track_test.cpp). Compared at
// every output time: x, y and the angle about z, 2 atan2(e3, e0), of each body; the largest difference in m or rad.
struct AxleRun {
  std::string status;
  double error = 0.0, out_of_plane = 0.0, max_violation = 0.0, nonconverged = -1.0;
  std::size_t compared = 0;
};

AxleRun run_spatial_axle(const std::string& name, const std::string& args) {
  const std::string out = fresh_dir(name);
  const CommandResult r =
      run_coordinator("--no-report --scene " + source_path("scenes/spatial_axle_moving_track.pbtxt") + " " + args, out);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  AxleRun run;
  const Summary s(out + "/summary.json");
  run.status = s.text("status");
  run.max_violation = s.number("max_constraint_violation");
  run.nonconverged = s.number("nonconverged_steps");
  const Csv c(out + "/trajectory.csv");
  const Csv ref(source_path("tests/reference/ref_axle_moving_track.csv"));
  for (std::size_t row = 0; row < c.rows(); ++row) {
    const double t = c.at(row, "t");
    const auto k = static_cast<std::size_t>(std::llround(t / 0.01));
    if (std::abs(t - 0.01 * static_cast<double>(k)) > 1e-9 || k >= ref.rows()) continue;
    EXPECT_NEAR(ref.at(k, "t"), t, 1e-12);
    for (const std::string body : {"carriage", "hanger", "load"}) {
      const double angle = 2.0 * std::atan2(c.at(row, body + ".e3"), c.at(row, body + ".e0"));
      run.error = std::max({run.error, std::abs(c.at(row, body + ".x") - ref.at(k, body + ".x")),
                            std::abs(c.at(row, body + ".y") - ref.at(k, body + ".y")),
                            std::abs(std::remainder(angle - ref.at(k, body + ".theta"), 2.0 * kPi))});
      run.out_of_plane = std::max({run.out_of_plane, std::abs(c.at(row, body + ".z")), std::abs(c.at(row, body + ".e1")),
                                   std::abs(c.at(row, body + ".e2"))});
    }
    ++run.compared;
  }
  return run;
}

TEST(SpatialAxle, AMovingGroundPointInSpaceFollowsThePlanarReferenceAtSecondOrder) {
  // Runs: the scene's staggered-projected (eps 1e-9, tol 1e-11) at h = 1e-3 s and h/2 over ipc. Measured: error
  // 1.1e-6 at 1e-3 s (the planar scene's own run: 1.9e-6); the bound 1e-5 is the planar test's. A wrong time
  // term is far outside it: the planar scene without the track's p_tt parts from the reference by 0.36 m.
  // Order: e(h) / e(h/2) ~ 4 (log2 within 2 +- 0.3). The motion stays in the plane (z, e1, e2 exactly 0: every
  // force and row is symmetric about it), and projected rows hold to 1e-12 (1e4 ulps of the O(1) m coordinates).
  const AxleRun coarse = run_spatial_axle("spatial_axle_h", "");
  const AxleRun fine = run_spatial_axle("spatial_axle_h2", "--step 0.0005");
  for (const AxleRun* r : {&coarse, &fine}) {
    EXPECT_EQ(r->status, "ok");
    EXPECT_EQ(r->nonconverged, 0.0);
    EXPECT_EQ(r->compared, 201u);
    EXPECT_LE(r->max_violation, 1e-12);
    EXPECT_LE(r->out_of_plane, 1e-15);
  }
  EXPECT_LE(coarse.error, 1e-5);
  EXPECT_NEAR(std::log2(coarse.error / fine.error), 2.0, 0.3) << coarse.error << " / " << fine.error;
  std::printf("[ measured ] against the planar reference: %.3g (h = 1e-3 s), %.3g (h = 5e-4 s)\n", coarse.error, fine.error);
}

// ---- the Simbody peer (optional: built where libsimbody-dev is installed, scripts/setup-peer.sh) ----

std::string simbody_peer() { return bin_path("simbody_peer"); }

// The largest difference of the named coordinates between two trajectories at their common rows (by index).
double largest_difference(const std::string& a, const std::string& b, const std::vector<std::string>& names) {
  const Csv x(a), y(b);
  EXPECT_EQ(x.rows(), y.rows());
  double d = 0.0;
  for (std::size_t row = 0; row < std::min(x.rows(), y.rows()); ++row) {
    EXPECT_NEAR(x.at(row, "t"), y.at(row, "t"), 1e-9);
    for (const std::string& n : names) d = std::max(d, std::abs(x.at(row, n) - y.at(row, n)));
  }
  return d;
}

TEST(SimbodyPeer, HeavyTopMatchesTheClosedForm) {
  // The peer on its own: Simbody's Ball mobilizer and Runge-Kutta-Merson at accuracy 1e-10 against the closed
  // form. Measured: 9.3e-9 relative to the precessed angle, 3,834 steps, 0.14 s.
  if (!std::filesystem::exists(simbody_peer())) GTEST_SKIP() << "simbody_peer is not built (libsimbody-dev absent)";
  const std::string out = fresh_dir("simbody_top");
  const CommandResult r = run_command(simbody_peer() + " --scene " + source_path("scenes/heavy_top.pbtxt") +
                                      " --accuracy 1e-10 --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Csv c(out + "/trajectory.csv");
  const std::size_t last = c.rows() - 1;
  const Eigen::Quaterniond e(c.at(last, "top.e0"), c.at(last, "top.e1"), c.at(last, "top.e2"), c.at(last, "top.e3"));
  const Eigen::Vector3d axis = e.toRotationMatrix().col(2);
  const double angle = precession_rate() * c.at(last, "t");
  EXPECT_LE(std::abs(std::remainder(std::atan2(axis.y(), axis.x()) - angle, 2 * kPi)) / angle, 1e-7);
}

TEST(SimbodyPeer, AgreesWithStaggerOnTheDoublePendulumAndBricard) {
  // Two independent formulations (Simbody: a tree of mobilizers in joint coordinates, Bricard's loop closed by
  // a ball and two angle constraints; Stagger: maximal coordinates, the staggered lambda equation) agree to
  // Stagger's own error. Measured: the double pendulum over 2 s, Simbody at 1e-8 against Stagger at h = 2.5e-4:
  // 1.27e-6 m; Bricard over 10 s, Simbody at 1e-9 against Stagger at the scene's h = 1e-3: 1.6e-4 m (2.1e-7 m
  // with --rtol 1e-8). Simbody at 1e-10 stops on Bricard at t = 1.67 s ("unable to advance time").
  if (!std::filesystem::exists(simbody_peer())) GTEST_SKIP() << "simbody_peer is not built (libsimbody-dev absent)";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"spatial_double_pendulum", "--end-time 2 --step 0.00025"}, {"bricard", ""}};
  const std::vector<std::string> names[] = {{"rod1.x", "rod1.y", "rod1.z", "rod2.x", "rod2.y", "rod2.z"},
                                            {"rod1.x", "rod1.y", "rod1.z", "rod3.x", "rod3.y", "rod3.z", "rod5.x", "rod5.y", "rod5.z"}};
  const double bounds[] = {3e-6, 2.5e-4};
  for (std::size_t k = 0; k < cases.size(); ++k) {
    const std::string scene = source_path("scenes/" + cases[k].first + ".pbtxt");
    const std::string ours = fresh_dir("sb_ours_" + cases[k].first), theirs = fresh_dir("sb_theirs_" + cases[k].first);
    CommandResult r = run_coordinator("--no-report --transport direct --scene " + scene + " " + cases[k].second, ours);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const std::string end = k == 0 ? " --end-time 2" : "";
    r = run_command(simbody_peer() + " --scene " + scene + " --accuracy " + (k == 0 ? "1e-8" : "1e-9") + end + " --out " + theirs);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const double d = largest_difference(ours + "/trajectory.csv", theirs + "/trajectory.csv", names[k]);
    EXPECT_LE(d, bounds[k]) << cases[k].first;
    std::printf("[ measured ] %s: Stagger against Simbody %.3g m\n", cases[k].first.c_str(), d);
  }
}

TEST(SimbodyPeer, SweepsBesideStaggerAgainstTheClosedForm) {
  // `sweep --simbody-accuracy` adds Simbody rows to the grid; with tests/reference/ref_heavy_top.csv (the steady
  // precession written out in closed form) every row has its trajectory error. Measured: Stagger --rtol 1e-4, 1e-6:
  // 6.1e-4, 1.8e-5; Simbody at 1e-6, 1e-8: 1.7e-4, 1.8e-6 (the quaternions made continuous on the double cover).
  if (!std::filesystem::exists(simbody_peer())) GTEST_SKIP() << "simbody_peer is not built (libsimbody-dev absent)";
  const std::string out = fresh_dir("simbody_sweep");
  const CommandResult r = run_command(bin_path("sweep") + " --scene " + source_path("scenes/heavy_top.pbtxt") +
                                      " --reference-dir " + source_path("tests/reference") +
                                      " --rtol 1e-4,1e-6 --simbody-accuracy 1e-6,1e-8 --repeat 1 --no-report --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string csv = slurp(out + "/sweep.csv");
  std::vector<double> simbody, staggered;
  std::stringstream lines(csv);
  std::string line, header;
  std::getline(lines, header);
  while (std::getline(lines, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
    ASSERT_GE(cells.size(), 22u) << line;
    EXPECT_EQ(cells[12], "ok") << line;
    (cells[1] == "simbody" ? simbody : staggered).push_back(std::strtod(cells[19].c_str(), nullptr));
  }
  ASSERT_EQ(simbody.size(), 2u);
  ASSERT_EQ(staggered.size(), 2u);
  EXPECT_LE(simbody[1], 5e-6) << "Simbody at 1e-8 against the closed form";
  EXPECT_GE(simbody[0] / simbody[1], 30.0);
  EXPECT_LE(staggered[1], 100 * 1e-6) << "Stagger within 100 x rtol (issue 10's proportionality)";
  EXPECT_GE(staggered[0] / staggered[1], 10.0);
}

}  // namespace
}  // namespace stagger::test
