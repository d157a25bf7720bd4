// pyrotsph: the Benz & Asphaug (1994) fracture model — scalar damage D, Weibull flaws, Grady-Kipp
// crack growth (the OpenSPH variant: the cube root s = D^(1/3) is integrated). Pure functions,
// testable without a simulation (see docs/fix_rotsph_flaws.md and docs/pair_rotsph_solid.md).
//
// Flaws: the j-th flaw (j = 1, 2, ...) of a body of volume V has the activation strain
//   eps_j = (j / (k V))^(1/m),
// and goes to a uniformly random particle of the body; flaws are drawn until every particle holds
// at least one (coupon collector: N H_N ~ N (ln N + 0.577) flaws in total). Per particle we keep
// the number of flaws n, the lowest and the highest activation strain (eps_min, eps_max); the
// number of active flaws at strain eps is the Weibull law through those two points (OpenSPH):
//   n_act = 0                                  for eps <= eps_min,
//   n_act = min((eps/eps_min)^m_i, n)           otherwise, m_i = ln n / ln(eps_max/eps_min)
// (n = 1: n_act = 1), which is exact at eps_min (1 flaw) and at eps_max (n flaws).
// Growth:  ds/dt = n_act^(1/3) c_g / (2h),  s = D^(1/3),  c_g = cg_frac * longitudinal speed,
// with the local strain eps = sigma_max / ((1 - D) E), sigma_max the largest principal value of
// the (damaged) total stress -p I + S and E Young's modulus.
#ifndef PYROTSPH_FRACTURE_H
#define PYROTSPH_FRACTURE_H

#include <cmath>
#include <cstdint>

namespace PyroSPH {
namespace fracture {

  // Random numbers, fixed here so that a seed gives the same flaws on every machine and compiler:
  // xoshiro256** (Blackman & Vigna), state filled by splitmix64 from the seed; integers in [0, n)
  // by Lemire's multiply-shift with rejection (unbiased).
  class Rng {
   public:
    explicit Rng(uint64_t seed);
    inline uint64_t next()
    {
      const uint64_t r = rotl(s[1] * 5, 7) * 9;
      const uint64_t t = s[1] << 17;
      s[2] ^= s[0];
      s[3] ^= s[1];
      s[1] ^= s[2];
      s[0] ^= s[3];
      s[2] ^= t;
      s[3] = rotl(s[3], 45);
      return r;
    }
    inline uint64_t below(uint64_t n)
    {
      unsigned __int128 mm = (unsigned __int128) next() * n;
      uint64_t lo = (uint64_t) mm;
      if (lo < n) {
        const uint64_t thr = (0 - n) % n;
        while (lo < thr) {
          mm = (unsigned __int128) next() * n;
          lo = (uint64_t) mm;
        }
      }
      return (uint64_t) (mm >> 64);
    }

   private:
    uint64_t s[4];
    static inline uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  };

  // Draw flaws j = 1, 2, ... to particles 0..n-1 (in the caller's order: sorted atom IDs) until
  // every particle holds one. On return count[i] is the number of flaws of particle i, first[i]
  // and last[i] the indices j of its first and last flaw. Returns the total number of flaws.
  // Cost: O(total flaws) = O(n log n) draws, memory 20 bytes per particle.
  uint64_t draw_flaws(uint64_t n, uint64_t seed, uint32_t *count, uint64_t *first, uint64_t *last);

  // (1/(k V))^(1/m), computed without forming k V (which can overflow).
  inline double weakest_strain(double k, double m, double volume)
  {
    return 1.0 / (std::pow(k, 1.0 / m) * std::pow(volume, 1.0 / m));
  }
  // eps_j = (j/(k V))^(1/m) given weakest = (1/(k V))^(1/m)
  inline double activation_strain(uint64_t j, double weakest, double m)
  {
    return weakest * std::pow((double) j, 1.0 / m);
  }

  // Number of active flaws (a real number: the Weibull interpolation above).
  inline double active_flaws(double eps, double eps_min, double eps_max, int n)
  {
    if (!(eps > eps_min) || n <= 0) return 0.0;
    if (n == 1 || !(eps < eps_max)) return (double) n;
    // (eps/eps_min)^m_i = n^(ln(eps/eps_min) / ln(eps_max/eps_min)) <= n here
    return std::exp(std::log((double) n) * std::log(eps / eps_min) / std::log(eps_max / eps_min));
  }

  // d(D^(1/3))/dt = n_act^(1/3) c_g / (2h)
  inline double growth_rate(double n_act, double cg, double h)
  {
    return n_act > 0.0 ? std::cbrt(n_act) * cg / (2.0 * h) : 0.0;
  }

  // Largest eigenvalue of a symmetric tensor (Voigt xx yy zz xy xz yz), closed form
  // (trigonometric solution of the characteristic cubic).
  inline double max_principal(const double *a)
  {
    const double p1 = a[3] * a[3] + a[4] * a[4] + a[5] * a[5];
    if (p1 == 0.0) return std::fmax(a[0], std::fmax(a[1], a[2]));
    const double q = (a[0] + a[1] + a[2]) / 3.0;
    const double b0 = a[0] - q, b1 = a[1] - q, b2 = a[2] - q;
    const double p2 = b0 * b0 + b1 * b1 + b2 * b2 + 2.0 * p1;
    const double p = std::sqrt(p2 / 6.0);
    const double det = b0 * (b1 * b2 - a[5] * a[5]) - a[3] * (a[3] * b2 - a[5] * a[4]) +
        a[4] * (a[3] * a[5] - b1 * a[4]);
    double r = det / (2.0 * p * p * p);
    r = r < -1.0 ? -1.0 : (r > 1.0 ? 1.0 : r);
    return q + 2.0 * p * std::cos(std::acos(r) / 3.0);
  }

  // An upper bound of the largest eigenvalue (Gershgorin): a cheap test before max_principal.
  inline double max_principal_bound(const double *a)
  {
    const double ax = std::fabs(a[3]), ay = std::fabs(a[4]), az = std::fabs(a[5]);
    return std::fmax(a[0] + ax + ay, std::fmax(a[1] + ax + az, a[2] + ay + az));
  }

  // Rate of s = D^(1/3) of one particle with (damaged) total stress sigma (Voigt), damage D = s^3,
  // flaws (n, eps_min, eps_max), Young's modulus E, crack speed cg and smoothing length h.
  inline double damage_rate(const double *sigma, double s, int n, double eps_min, double eps_max,
                            double E, double cg, double h)
  {
    if (n <= 0 || s >= 1.0) return 0.0;
    const double D = s * s * s;
    const double e_red = (1.0 - D) * E;    // the damaged material's modulus
    if (max_principal_bound(sigma) <= eps_min * e_red) return 0.0;
    const double eps = max_principal(sigma) / e_red;
    return growth_rate(active_flaws(eps, eps_min, eps_max, n), cg, h);
  }

}    // namespace fracture
}    // namespace PyroSPH

// C entry points for tests (Python ctypes on the loaded plugin); not used by LAMMPS.
extern "C" {
// Draw the flaws of a body of n particles (in order) with Weibull k, m and volume V: fills
// count[n], eps_min[n], eps_max[n]; returns the total number of flaws.
long long pyrotsph_draw_flaws(long long n, unsigned long long seed, double k, double m, double volume,
                              int *count, double *eps_min, double *eps_max);
// fracture::damage_rate for a stress given as 6 Voigt components.
double pyrotsph_damage_rate(const double *sigma, double s, int n, double eps_min, double eps_max,
                            double E, double cg, double h);
}
#endif
