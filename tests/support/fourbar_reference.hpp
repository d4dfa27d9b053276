// The N four-bar mechanism (scene fourbar:N, IFToMM benchmark A02) on its physical branch, reduced to
// one coordinate: every crank at the same angle theta (rad, from +x), every coupler horizontal, its
// centre at (i - 1/2 + cos theta, sin theta). An independent reference for the engine's crank angles,
// written from the benchmark's definition, not from the scene code:
//
//   T = 1/2 J theta'^2,  J = (N + 1) m L^2/3 + N m L^2 = (4N + 1)/3 kg m^2  (N + 1 cranks about their
//       pivots, N couplers translating on circles of radius L: each moves with speed L |theta'|)
//   V = g sin(theta) ((N + 1) m L/2 + N m L) = g (3N + 1)/2 sin(theta) J   (heights of the centres)
//   theta'' = -kappa cos(theta),  kappa = 3 g (3N + 1) / (2 (4N + 1))  (1/s^2), L = m = 1, g = 9.81
//
// with theta(0) = pi/2 and theta'(0) = -1 rad/s (the tips move at +1 m/s in x). Along it
// E = 1/2 theta'^2 + kappa sin(theta) (per unit J) is conserved; theta passes the singular positions
// (all bars horizontal) at theta = k pi.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

namespace stagger::test::fourbar {

inline constexpr double kG = 9.81;  // m/s^2, the benchmark's (and the scene's) gravity

struct BranchState {
  double theta = 0.0;   // rad, the common crank angle
  double thetad = 0.0;  // rad/s
};

/// kappa of theta'' = -kappa cos(theta) for N loops (1/s^2).
inline double kappa(int loops) { return 3.0 * kG * (3.0 * loops + 1.0) / (2.0 * (4.0 * loops + 1.0)); }

/// J of T = 1/2 J theta'^2 (kg m^2) and the factor c of V = c sin(theta) (J).
inline double inertia(int loops) { return (4.0 * loops + 1.0) / 3.0; }
inline double weight_moment(int loops) { return kG * (3.0 * loops + 1.0) / 2.0; }

inline BranchState initial_state() { return {std::acos(-1.0) / 2.0, -1.0}; }

/// Energy per unit J: 1/2 theta'^2 + kappa sin(theta) (1/s^2).
inline double energy(int loops, const BranchState& s) {
  return 0.5 * s.thetad * s.thetad + kappa(loops) * std::sin(s.theta);
}

/// One classical Runge-Kutta step of theta'' = -kappa cos(theta).
inline BranchState rk4_step(double k, const BranchState& s, double h) {
  auto f = [k](const BranchState& y) { return BranchState{y.thetad, -k * std::cos(y.theta)}; };
  auto add = [](const BranchState& y, const BranchState& d, double c) {
    return BranchState{y.theta + c * d.theta, y.thetad + c * d.thetad};
  };
  const BranchState k1 = f(s), k2 = f(add(s, k1, h / 2)), k3 = f(add(s, k2, h / 2)), k4 = f(add(s, k3, h));
  return {s.theta + h / 6 * (k1.theta + 2 * k2.theta + 2 * k3.theta + k4.theta),
          s.thetad + h / 6 * (k1.thetad + 2 * k2.thetad + 2 * k3.thetad + k4.thetad)};
}

/// One step of the trapezoidal rule (the engine's displacement integrator) on the same equation,
/// its implicit equation solved by Newton to rounding: the discretization error to expect at h.
inline BranchState trapezoid_step(double k, const BranchState& s, double h) {
  const double a0 = -k * std::cos(s.theta);
  double theta = s.theta + h * s.thetad + h * h / 2 * a0;  // Newton from the Taylor point
  for (int it = 0; it < 50; ++it) {
    // theta1 = theta0 + h/2 (v0 + v1), v1 = v0 + h/2 (a0 + a1)  =>  r(theta1) = 0:
    const double r = theta - s.theta - h * s.thetad - h * h / 4 * (a0 - k * std::cos(theta));
    const double dr = 1.0 - h * h / 4 * k * std::sin(theta);
    const double step = r / dr;
    theta -= step;
    if (std::abs(step) <= 1e-16 * (1.0 + std::abs(theta))) break;
  }
  return {theta, s.thetad + h / 2 * (a0 - k * std::cos(theta))};
}

/// The branch at t = j * interval, j = 0 .. round(end_time / interval), integrated with `step`
/// (interval a whole number of steps) by RK4 (trapezoid = false) or the trapezoidal rule.
inline std::vector<BranchState> solve(int loops, double end_time, double interval, double step, bool trapezoid = false) {
  const double k = kappa(loops);
  const auto samples = static_cast<std::int64_t>(std::llround(end_time / interval));
  const auto per = static_cast<std::int64_t>(std::llround(interval / step));
  std::vector<BranchState> out{initial_state()};
  BranchState s = initial_state();
  for (std::int64_t j = 0; j < samples; ++j) {
    for (std::int64_t i = 0; i < per; ++i) s = trapezoid ? trapezoid_step(k, s, step) : rk4_step(k, s, step);
    out.push_back(s);
  }
  return out;
}

/// How many times theta crosses a multiple of pi (a singular position) between two states.
inline int singular_passes(const BranchState& from, const BranchState& to) {
  const double pi = std::acos(-1.0);
  return static_cast<int>(std::abs(std::floor(to.theta / pi) - std::floor(from.theta / pi)));
}

}  // namespace stagger::test::fourbar
