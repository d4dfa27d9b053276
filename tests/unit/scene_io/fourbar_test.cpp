// The generated N four-bar mechanism, `fourbar:N` (scene_io/src/scene.cpp, fourbar_scene; IFToMM
// benchmark A02), and its one-coordinate reference (tests/support/fourbar_reference.hpp).
// References: the benchmark's definition (n = 4N + 1 coordinates, m = 4N rows, one degree of
// freedom, the start on the constraints), central finite differences of Phi for B, the reduced
// Lagrangian T(theta'), V(theta) of the reference header against the full model's energies and its
// index-1 accelerations, and for the reference itself its order, its energy and a quadrature of the
// time to the first singular position.
//
// Finite-difference error model (as in tests/unit/core/model_test.cpp): a central difference with
// d = 1e-6 has truncation error d^2/6 |Phi'''| <= 2e-13 (|Phi'''| <= L = 1 m) and rounding error
// ~ 2^-53 |Phi terms| / d; the terms are positions up to N + 1 = 41 m, so ~1e-8 for N = 40. The
// tolerance is 1e-8 (1 + max |q|), about 10x that.
#include <cmath>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "fourbar_reference.hpp"
#include "scene_io/scene.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/model.hpp"

namespace stagger::scene_model {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
namespace fb = test::fourbar;

constexpr double kFdStep = 1e-6;
constexpr double kFdRel = 1e-8;
const double kPi = std::acos(-1.0);

// Index of each coordinate by its name (crank<i>.theta, coupler<i>.x, .y, .theta).
std::map<std::string, int> coordinate_index(const Model& model) {
  std::map<std::string, int> index;
  for (int j = 0; j < model.n(); ++j) index[model.coordinate_names()[static_cast<std::size_t>(j)]] = j;
  return index;
}

// The physical branch at (theta, thetad) in the scene's coordinates (q, v), built from the
// benchmark's geometry by name, not from the scene code: crank i at theta; coupler i (between cranks
// i-1 and i) horizontal, its centre at (i - 1/2 + cos theta, sin theta), moving with the tips.
struct FullState {
  VectorXd q, v;
};
FullState branch_state(const Model& model, int loops, const fb::BranchState& s) {
  const auto at = coordinate_index(model);
  FullState out{VectorXd::Zero(model.n()), VectorXd::Zero(model.n())};
  for (int i = 0; i <= loops; ++i) {
    const int k = at.at("crank" + std::to_string(i) + ".theta");
    out.q[k] = s.theta;
    out.v[k] = s.thetad;
  }
  for (int i = 1; i <= loops; ++i) {
    const std::string c = "coupler" + std::to_string(i);
    out.q[at.at(c + ".x")] = i - 0.5 + std::cos(s.theta);
    out.q[at.at(c + ".y")] = std::sin(s.theta);
    out.v[at.at(c + ".x")] = -std::sin(s.theta) * s.thetad;
    out.v[at.at(c + ".y")] = std::cos(s.theta) * s.thetad;
  }
  return out;
}

MatrixXd central_difference_B(const Model& model, const VectorXd& q) {
  const VectorXd v = VectorXd::Zero(model.n());
  MatrixXd fd(model.m(), model.n());
  for (int j = 0; j < model.n(); ++j) {
    const VectorXd dq = kFdStep * VectorXd::Unit(model.n(), j);
    fd.col(j) = (model.phi(q + dq, v, 0.0) - model.phi(q - dq, v, 0.0)) / (2 * kFdStep);
  }
  return fd;
}

// ---------------------------------------------------------------------------------------------
// The scene.

TEST(FourBarScene, BuildsWithTheBenchmarkSizesAndAConsistentStart) {
  for (int loops : {1, 10, 40}) {
    const LoadedScene loaded = load_scene_file("fourbar:" + std::to_string(loops));
    EXPECT_EQ(loaded.source, "fourbar:" + std::to_string(loops));
    EXPECT_EQ(loaded.scene.name(), "fourbar_" + std::to_string(loops));
    const Model model(loaded.description());
    // N + 1 rotors (1 coordinate) and N planar couplers (3); two revolutes (2 rows each) per coupler.
    ASSERT_EQ(model.n(), 4 * loops + 1) << loops;
    ASSERT_EQ(model.m(), 4 * loops) << loops;
    EXPECT_TRUE(model.conservative()) << loops;  // gravity only: the energy column is a check
    EXPECT_EQ(model.row_names().front(), "left1.1");
    EXPECT_EQ(model.row_names().back(), "right" + std::to_string(loops) + ".2");
    // The start is the branch at theta = pi/2, theta' = -1 rad/s (tips at +1 m/s in x).
    const FullState start = branch_state(model, loops, fb::initial_state());
    EXPECT_LE((model.initial_q() - start.q).cwiseAbs().maxCoeff(), 1e-15) << loops;
    EXPECT_LE((model.initial_v() - start.v).cwiseAbs().maxCoeff(), 1e-15) << loops;
    // What the coordinator requires (run.cpp, require_initial_state): |Phi| and |B v| within
    // solver.initial_tolerance. Both are cos(pi/2) = 6.1e-17 in double, times L = 1 m.
    const VectorXd q = model.initial_q(), v = model.initial_v();
    const double phi = model.phi(q, v, 0.0).cwiseAbs().maxCoeff();
    const double phi_d = (model.B(q, 0.0) * v).cwiseAbs().maxCoeff();
    EXPECT_LE(phi, 1e-16) << loops;
    EXPECT_LE(phi_d, 1e-16) << loops;
    EXPECT_LE(std::max(phi, phi_d), loaded.scene.solver().initial_tolerance()) << loops;
    // The index-1 start the coordinator computes from it holds B a + g = 0.
    const InitialState init = consistent_initial_state(model, q, v, 0.0);
    EXPECT_LE((model.B(q, 0.0) * init.a + model.g(q, v, 0.0)).cwiseAbs().maxCoeff(), 1e-9) << loops;
    // The benchmark's 10 s, the staggered solver.
    EXPECT_EQ(loaded.scene.solver().end_time(), 10.0);
    EXPECT_EQ(loaded.scene.solver().constraint_solver(), "staggered");
  }
}

TEST(FourBarScene, JacobianMatchesCentralDifferences) {
  std::mt19937 rng(2011);  // fixed seed
  std::normal_distribution<double> noise(0.0, 0.1);
  for (int loops : {1, 10, 40}) {
    const Model model(load_scene_file("fourbar:" + std::to_string(loops)).description());
    // The start, a singular position (all bars horizontal: two x rows of each coupler have the same
    // gradient) and a point off the constraints.
    VectorXd off = model.initial_q();
    for (int j = 0; j < model.n(); ++j) off[j] += noise(rng);
    const std::vector<std::pair<const char*, VectorXd>> points = {
        {"start", model.initial_q()}, {"singular", branch_state(model, loops, {0.0, 0.0}).q}, {"off", off}};
    for (const auto& [name, q] : points) {
      const MatrixXd B = model.B(q, 0.0);
      const MatrixXd fd = central_difference_B(model, q);
      const double tol = kFdRel * (1.0 + q.cwiseAbs().maxCoeff());
      EXPECT_LE((B - fd).cwiseAbs().maxCoeff(), tol) << "N = " << loops << " at " << name;
      // The sparse B the solvers use above 64 rows has the same entries.
      EXPECT_EQ((B - MatrixXd(model.B_sparse(q, 0.0))).cwiseAbs().maxCoeff(), 0.0) << "N = " << loops << " at " << name;
    }
  }
}

TEST(FourBarScene, SingularPositionLosesOneRankPerLoop) {
  // Reference: the benchmark's singular position. With every bar horizontal, the x rows of a
  // coupler's two ends both read x_coupler' = 0 (the tips move vertically), so each loop loses one
  // rank: rank B = 3N, and N + 1 velocity directions are free (the crank rates). Off it, full rank 4N.
  for (int loops : {1, 10}) {
    const Model model(load_scene_file("fourbar:" + std::to_string(loops)).description());
    const Eigen::FullPivLU<MatrixXd> singular(model.B(branch_state(model, loops, {0.0, 0.0}).q, 0.0));
    const Eigen::FullPivLU<MatrixXd> regular(model.B(branch_state(model, loops, {0.3, 0.0}).q, 0.0));
    EXPECT_EQ(singular.rank(), 3 * loops) << loops;
    EXPECT_EQ(regular.rank(), 4 * loops) << loops;
  }
}

TEST(FourBarScene, BranchIsTheReducedEquationOfTheReference) {
  // Reference: the reduced Lagrangian of fourbar_reference.hpp, T = 1/2 J theta'^2 and
  // V = c sin(theta) with J = (4N + 1)/3 and c = g (3N + 1)/2, against the model's energies; and its
  // equation theta'' = -kappa cos(theta) against the full model's index-1 accelerations (a solve of
  // [M B^T; B 0]), which must give every crank theta'', every coupler no angular acceleration and its
  // centre the tip's acceleration. Both sides are exact; tolerances are rounding (1e-12 relative).
  for (int loops : {1, 10, 40}) {
    const Model model(load_scene_file("fourbar:" + std::to_string(loops)).description());
    const auto at = coordinate_index(model);
    for (const fb::BranchState s : {fb::BranchState{0.3, -2.0}, {1.2, 0.5}, {2.5, -6.0}, {-2.0, 4.0}}) {
      const FullState x = branch_state(model, loops, s);
      EXPECT_LE(model.phi(x.q, x.v, 0.0).cwiseAbs().maxCoeff(), 1e-14) << loops << " theta " << s.theta;
      EXPECT_LE((model.B(x.q, 0.0) * x.v).cwiseAbs().maxCoeff(), 1e-13) << loops << " theta " << s.theta;
      const double T = 0.5 * fb::inertia(loops) * s.thetad * s.thetad;
      const double V = fb::weight_moment(loops) * std::sin(s.theta);
      EXPECT_NEAR(model.kinetic_energy(x.v), T, 1e-12 * (1 + T)) << loops;
      EXPECT_NEAR(model.potential_energy(x.q, 0.0), V, 1e-12 * (1 + std::abs(V))) << loops;

      const InitialState init = consistent_initial_state(model, x.q, x.v, 0.0);
      const double thetadd = -fb::kappa(loops) * std::cos(s.theta);
      const double tip_xdd = -std::cos(s.theta) * s.thetad * s.thetad - std::sin(s.theta) * thetadd;
      const double tip_ydd = -std::sin(s.theta) * s.thetad * s.thetad + std::cos(s.theta) * thetadd;
      const double tol = 1e-10 * (1.0 + s.thetad * s.thetad + fb::kappa(loops));
      for (int i = 0; i <= loops; ++i) {
        EXPECT_NEAR(init.a[at.at("crank" + std::to_string(i) + ".theta")], thetadd, tol) << loops << " crank " << i;
      }
      for (int i = 1; i <= loops; ++i) {
        const std::string c = "coupler" + std::to_string(i);
        EXPECT_NEAR(init.a[at.at(c + ".theta")], 0.0, tol) << loops << " " << c;
        EXPECT_NEAR(init.a[at.at(c + ".x")], tip_xdd, tol) << loops << " " << c;
        EXPECT_NEAR(init.a[at.at(c + ".y")], tip_ydd, tol) << loops << " " << c;
      }
    }
  }
}

TEST(FourBarScene, RefusesNOutsideTheBenchmarkRange) {
  // Reference: scene.hpp: N = 1..kFourBarMaxLoops (40); anything else is a bad scene naming it.
  for (const char* name : {"fourbar:0", "fourbar:41", "fourbar:x"}) {
    try {
      (void)load_scene_file(name);
      ADD_FAILURE() << name << " loaded";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::bad_scene) << name;
      EXPECT_NE(std::string(e.what()).find("N must be 1..40"), std::string::npos) << e.what();
    }
  }
}

// ---------------------------------------------------------------------------------------------
// The reference.

TEST(FourBarReference, RungeKuttaIsFourthOrderAndKeepsTheEnergy) {
  // Reference: RK4's order 4 (halving the step shrinks the error 16x: differences of successive
  // halvings fall by 2^4; measured 4.14 and 4.21 from 2e-3 s, 4.5 from 4e-3 s, not yet asymptotic)
  // and the conserved E = 1/2 theta'^2 + kappa sin(theta).
  for (int loops : {1, 40}) {
    const double t_end = 10.0;
    const double a = fb::solve(loops, t_end, t_end, 2e-3).back().theta;
    const double b = fb::solve(loops, t_end, t_end, 1e-3).back().theta;
    const double c = fb::solve(loops, t_end, t_end, 5e-4).back().theta;
    EXPECT_NEAR(std::log2(std::abs(a - b) / std::abs(b - c)), 4.0, 0.3) << loops << ": " << a << " " << b << " " << c;
    // The step the integration tests use, 1e-4: truncation (b - c) (1e-4/5e-4)^4 ~ 1e-14 rad, below
    // the rounding of 1e5 steps (~1e-12 rad).
    const std::vector<fb::BranchState> fine = fb::solve(loops, t_end, 0.01, 1e-4);
    double drift = 0.0;
    for (const fb::BranchState& s : fine) {
      drift = std::max(drift, std::abs(fb::energy(loops, s) - fb::energy(loops, fine[0])));
    }
    EXPECT_LE(drift, 1e-10 * fb::energy(loops, fine[0])) << loops;
    EXPECT_NEAR(fine.back().theta, c, 1e-6) << loops;
    // Several singular positions in the 10 s (measured: 10 for N = 1 and N = 40).
    EXPECT_GE(fb::singular_passes(fine.front(), fine.back()), 8) << loops;
  }
}

TEST(FourBarReference, FirstSingularPositionAtTheQuadratureTime) {
  // Reference: from the energy, theta'^2 = 1 + 2 kappa (1 - sin theta), so theta reaches 0 (the
  // first singular position) at t1 = integral_0^{pi/2} dtheta / sqrt(1 + 2 kappa (1 - sin theta)),
  // by Simpson's rule on 20000 intervals (smooth integrand: error ~ 1e-15). The RK4 crossing is
  // located between two samples 1e-4 s apart by the cubic Hermite through both (error ~ h^4 theta''''
  // ~ 1e-14 s), so the two agree to 1e-10 s.
  for (int loops : {1, 10, 40}) {
    const double k = fb::kappa(loops);
    auto f = [k](double th) { return 1.0 / std::sqrt(1.0 + 2.0 * k * (1.0 - std::sin(th))); };
    const int intervals = 20000;
    const double dth = (kPi / 2) / intervals;
    double sum = f(0.0) + f(kPi / 2);
    for (int i = 1; i < intervals; ++i) sum += (i % 2 == 1 ? 4.0 : 2.0) * f(i * dth);
    const double t1 = sum * dth / 3.0;

    const double h = 1e-4;
    fb::BranchState s = fb::initial_state();
    double t = 0.0;
    while (true) {
      const fb::BranchState next = fb::rk4_step(k, s, h);
      if (next.theta <= 0.0) {
        // Hermite cubic on [t, t + h] through (theta, theta') at both ends; bisection for its root.
        auto p = [&](double u) {
          const double u2 = u * u, u3 = u2 * u;
          return (2 * u3 - 3 * u2 + 1) * s.theta + (u3 - 2 * u2 + u) * h * s.thetad + (-2 * u3 + 3 * u2) * next.theta +
                 (u3 - u2) * h * next.thetad;
        };
        double lo = 0.0, hi = 1.0;
        for (int it = 0; it < 60; ++it) (p(0.5 * (lo + hi)) > 0.0 ? lo : hi) = 0.5 * (lo + hi);
        t += 0.5 * (lo + hi) * h;
        break;
      }
      s = next;
      t += h;
    }
    EXPECT_NEAR(t, t1, 1e-10) << "N = " << loops;
  }
}

TEST(FourBarReference, TrapezoidIsSecondOrder) {
  // Reference: the trapezoidal rule (the engine's displacement integrator) on the reduced equation
  // has global error O(h^2): against RK4 at 1e-4, halving h shrinks the error at 10 s by 2^2.
  const int loops = 40;
  const double exact = fb::solve(loops, 10.0, 10.0, 1e-4).back().theta;
  const double e1 = std::abs(fb::solve(loops, 10.0, 10.0, 1e-3, true).back().theta - exact);
  const double e2 = std::abs(fb::solve(loops, 10.0, 10.0, 5e-4, true).back().theta - exact);
  EXPECT_NEAR(std::log2(e1 / e2), 2.0, 0.1) << "e(1e-3) = " << e1 << ", e(5e-4) = " << e2;
}

}  // namespace
}  // namespace stagger::scene_model
