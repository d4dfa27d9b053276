#include "stagger_core/hermite.hpp"

#include <cmath>

#include <gtest/gtest.h>

namespace stagger::core {
namespace {

// x = sin(t) over [t0, t0 + h] from x, x', x'' at both ends: the value exact at the ends, its error falling as
// h^6 and the derivative's as h^5 (halving h divides them by 64 and 32; measured at s = 0.37: 78x, 73x and
// 40x, 36x from h = 0.4 to 0.1, the next terms still showing).
TEST(QuinticHermite, InterpolatesToSixthOrderAndItsDerivativeToFifth) {
  const double t0 = 0.3;
  auto errors = [&](double h, double s) {
    const QuinticHermite w(s);
    const double t1 = t0 + h, t = t0 + s * h;
    const double x = w.p0 * std::sin(t0) + w.p1 * std::sin(t1) + h * (w.m0 * std::cos(t0) + w.m1 * std::cos(t1)) +
                     h * h * (w.c0 * -std::sin(t0) + w.c1 * -std::sin(t1));
    const double dx = w.dp * (std::sin(t1) - std::sin(t0)) / h + w.dm0 * std::cos(t0) + w.dm1 * std::cos(t1) +
                      h * (w.dc0 * -std::sin(t0) + w.dc1 * -std::sin(t1));
    return std::pair{x - std::sin(t), dx - std::cos(t)};
  };
  for (double s : {0.0, 1.0}) {
    EXPECT_NEAR(errors(0.4, s).first, 0.0, 1e-16) << s;
    EXPECT_NEAR(errors(0.4, s).second, 0.0, 1e-15) << s;
  }
  double previous = 0.0, previous_d = 0.0;
  for (double h : {0.4, 0.2, 0.1}) {
    const auto [e, d] = errors(h, 0.37);
    EXPECT_LT(std::abs(e), 1e-6 * std::pow(h / 0.4, 6)) << h;
    if (previous > 0.0) {
      EXPECT_GT(previous / std::abs(e), 55.0) << h;    // 2^6 = 64
      EXPECT_GT(previous_d / std::abs(d), 27.0) << h;  // 2^5 = 32
    }
    previous = std::abs(e);
    previous_d = std::abs(d);
  }
}

}  // namespace
}  // namespace stagger::core
