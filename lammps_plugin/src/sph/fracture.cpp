// pyrotsph: Weibull flaw drawing and the C entry points of the fracture model (see fracture.h).
#include "fracture.h"

#include <vector>

namespace PyroSPH {
namespace fracture {

  namespace {
    uint64_t splitmix64(uint64_t &x)
    {
      uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
      z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
      z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
      return z ^ (z >> 31);
    }

    // One record per particle, touched together by each draw (one cache line, not three).
    template <class I> struct Slot {
      I count, first, last;
    };

    // The draw loop. Indices of the next draws are generated LOOKAHEAD ahead and their slots
    // prefetched: the loop is bound by cache misses on the per-particle records for large n.
    template <class I>
    uint64_t draw(uint64_t n, Rng &rng, uint32_t *count, uint64_t *first, uint64_t *last)
    {
      std::vector<Slot<I>> slot(n, Slot<I>{0, 0, 0});
      constexpr int LOOKAHEAD = 16;    // a power of two
      uint64_t ring[LOOKAHEAD];
      for (int k = 0; k < LOOKAHEAD; k++) {
        ring[k] = rng.below(n);
        __builtin_prefetch(&slot[ring[k]], 1);
      }
      uint64_t covered = 0, j = 0;
      while (covered < n) {
        const int k = (int) (j & (LOOKAHEAD - 1));
        const uint64_t i = ring[k];
        ring[k] = rng.below(n);
        __builtin_prefetch(&slot[ring[k]], 1);
        ++j;
        Slot<I> &s = slot[i];
        if (s.count == 0) {
          s.first = (I) j;
          ++covered;
        }
        s.last = (I) j;
        ++s.count;
      }
      for (uint64_t i = 0; i < n; i++) {
        count[i] = (uint32_t) slot[i].count;
        first[i] = slot[i].first;
        last[i] = slot[i].last;
      }
      return j;
    }
  }    // namespace

  Rng::Rng(uint64_t seed)
  {
    uint64_t x = seed;
    for (auto &w : s) w = splitmix64(x);
  }

  uint64_t draw_flaws(uint64_t n, uint64_t seed, uint32_t *count, uint64_t *first, uint64_t *last)
  {
    if (n == 0) return 0;
    Rng rng(seed);
    // 32-bit records while the flaw indices surely fit: the total is n (ln n + 0.58) with a
    // standard deviation of 1.28 n, far below 2^32 for n <= 5e7.
    if (n <= 50000000ULL) return draw<uint32_t>(n, rng, count, first, last);
    return draw<uint64_t>(n, rng, count, first, last);
  }

}    // namespace fracture
}    // namespace PyroSPH

using namespace PyroSPH;

extern "C" long long pyrotsph_draw_flaws(long long n, unsigned long long seed, double k, double m,
                                         double volume, int *count, double *eps_min, double *eps_max)
{
  if (n <= 0 || !(k > 0.0) || !(m > 0.0) || !(volume > 0.0)) return -1;
  std::vector<uint32_t> c(n);
  std::vector<uint64_t> f(n), l(n);
  const uint64_t total = fracture::draw_flaws((uint64_t) n, seed, c.data(), f.data(), l.data());
  const double weakest = fracture::weakest_strain(k, m, volume);
  for (long long i = 0; i < n; i++) {
    count[i] = (int) c[i];
    eps_min[i] = fracture::activation_strain(f[i], weakest, m);
    eps_max[i] = fracture::activation_strain(l[i], weakest, m);
  }
  return (long long) total;
}

extern "C" double pyrotsph_damage_rate(const double *sigma, double s, int n, double eps_min,
                                       double eps_max, double E, double cg, double h)
{
  return fracture::damage_rate(sigma, s, n, eps_min, eps_max, E, cg, h);
}
