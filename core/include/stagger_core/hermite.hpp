// Dense output between the two ends of a step (docs/method.md 5.10): the quintic Hermite interpolant of a
// function from its values, first and second derivatives at both ends, of order 6 in the step (the cubic,
// from values and first derivatives, is of order 4).
#pragma once

namespace stagger::core {

/// The weights of the quintic Hermite at s = (t - t0)/h in [0, 1]:
///   x(t) = p0 x0 + p1 x1 + h (m0 x0' + m1 x1') + h^2 (c0 x0'' + c1 x1''),
///   x'(t) = dp (x1 - x0)/h + dm0 x0' + dm1 x1' + h (dc0 x0'' + dc1 x1'').
struct QuinticHermite {
  double p0, p1, m0, m1, c0, c1;  // the value's
  double dp, dm0, dm1, dc0, dc1;  // its derivative's (d/dt, with the h factors above)

  explicit QuinticHermite(double s) {
    const double s2 = s * s, s3 = s2 * s, s4 = s3 * s, s5 = s4 * s;
    p1 = 10 * s3 - 15 * s4 + 6 * s5;
    p0 = 1 - p1;
    m0 = s - 6 * s3 + 8 * s4 - 3 * s5;
    m1 = -4 * s3 + 7 * s4 - 3 * s5;
    c0 = 0.5 * (s2 - 3 * s3 + 3 * s4 - s5);
    c1 = 0.5 * (s3 - 2 * s4 + s5);
    dp = 30 * s2 - 60 * s3 + 30 * s4;
    dm0 = 1 - 18 * s2 + 32 * s3 - 15 * s4;
    dm1 = -12 * s2 + 28 * s3 - 15 * s4;
    dc0 = s - 4.5 * s2 + 6 * s3 - 2.5 * s4;
    dc1 = 1.5 * s2 - 4 * s3 + 2.5 * s4;
  }
};

}  // namespace stagger::core
