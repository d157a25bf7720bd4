// pyrotsph: the M4 cubic-spline SPH kernel in 3-D (support 2h) and its gravity kernel.
// W(r,h) = sigma/h^3 w(q), q = r/h, sigma = 1/pi:
//   w = 1 - 1.5 q^2 + 0.75 q^3   (q < 1),   0.25 (2 - q)^3   (1 <= q < 2),   0 otherwise.
#ifndef PYROTSPH_KERNEL_H
#define PYROTSPH_KERNEL_H

#include <cmath>

namespace PyroSPH {

struct CubicSpline {
  static constexpr double support = 2.0;    // in units of h
  static constexpr double sigma = 0.31830988618379067;    // 1/pi

  // W(r, h) [1/m^3]
  static inline double value(double r, double h)
  {
    const double hinv = 1.0 / h, q = r * hinv, n = sigma * hinv * hinv * hinv;
    if (q < 1.0) return n * (1.0 - 1.5 * q * q + 0.75 * q * q * q);
    if (q < 2.0) {
      const double t = 2.0 - q;
      return n * 0.25 * t * t * t;
    }
    return 0.0;
  }

  // (1/r) dW/dr within the support (r < 2h) as num / den [1/m^5], so that a caller can share
  // the division: inner sigma (2.25 r - 3h) / h^6, outer -(3/4) sigma (2h - r)^2 / (h^6 r), the
  // shell chosen without a branch. grad_i W_ij = (x_i - x_j) num / den. Negative inside.
  static inline void grad_over_r_parts(double r, double h, double &num, double &den)
  {
    const double h2 = h * h, t = 2.0 * h - r;
    const bool inner = r < h;
    num = inner ? sigma * (2.25 * r - 3.0 * h) : -0.75 * sigma * t * t;
    den = h2 * h2 * h2 * (inner ? 1.0 : r);
  }

  // (1/r) dW/dr [1/m^5], 0 beyond the support
  static inline double grad_over_r(double r, double h)
  {
    if (!(r < support * h)) return 0.0;
    double num, den;
    grad_over_r_parts(r, h, num, den);
    return num / den;
  }

  // Gravity kernel: the potential of a point mass smeared with W (r < 2h).
  // phi(r) = G m * potential(r, h) [1/m], -1/r outside the support.
  static inline double potential(double r, double h)
  {
    const double q = r / h;
    if (q < 1.0) {
      const double q2 = q * q;
      return (1.0 / h) * (2.0 / 3.0 * q2 - 0.3 * q2 * q2 + 0.1 * q2 * q2 * q - 7.0 / 5.0);
    }
    if (q < 2.0) {
      const double q2 = q * q;
      return (1.0 / h) * (4.0 / 3.0 * q2 - q2 * q + 0.3 * q2 * q2 - q2 * q2 * q / 30.0 - 1.6 +
                          1.0 / (15.0 * q));
    }
    return -1.0 / r;
  }

  // g(r) such that the softened acceleration is a = -G m g(r,h) (x_i - x_j): enclosed mass / r^3.
  static inline double force_over_r(double r, double h)
  {
    const double q = r / h, h3 = h * h * h;
    if (q < 1.0) return (1.0 / h3) * (4.0 / 3.0 - 1.2 * q * q + 0.5 * q * q * q);
    if (q < 2.0) {
      const double q3 = q * q * q;
      return (1.0 / h3) * (8.0 / 3.0 - 3.0 * q + 1.2 * q * q - q3 / 6.0 - 1.0 / (15.0 * q3));
    }
    return 1.0 / (r * r * r);
  }
};

}    // namespace PyroSPH
#endif
