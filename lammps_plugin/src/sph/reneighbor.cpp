// pyrotsph: when the SPH neighbour list must be rebuilt (reneighbor.h).
#include "reneighbor.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace PyroSPH {

namespace {
// cell coordinates in 21 bits each; far particles are clamped into the outermost cells, which
// only merges cells (a larger box: a more cautious bound)
constexpr int64_t OFF = int64_t(1) << 20;
inline int64_t coord(double x, double inv)
{
  const double lim = static_cast<double>(OFF - 2);
  return static_cast<int64_t>(std::fmin(std::fmax(std::floor(x * inv), -lim), lim));
}
inline uint64_t key(int64_t ix, int64_t iy, int64_t iz)
{
  return (uint64_t(ix + OFF) << 42) | (uint64_t(iy + OFF) << 21) | uint64_t(iz + OFF);
}
struct Cell {
  int64_t ix, iy, iz;
  double lo[3], hi[3];    // box of the displacement vectors [m]
  double dh;              // largest growth of h [m], at least 0 (as the bound of every pair)
};

// Cell key -> index, open addressing in a power-of-two table kept at most half full: one probe
// of a flat array where a node-based map allocated a node per cell (the test ran every step)
class CellIndex {
 public:
  explicit CellIndex(size_t expected) { rehash(std::max<size_t>(64, 2 * expected)); }
  // the index of key, or -1
  int find(uint64_t k) const
  {
    for (size_t s = slot(k);; s = (s + 1) & mask) {
      if (idx[s] < 0) return -1;
      if (keys[s] == k) return idx[s];
    }
  }
  // the index of key, inserting `next` if it is new (then inserted = true)
  int insert(uint64_t k, int next, bool &inserted)
  {
    if (2 * (count + 1) > keys.size()) rehash(2 * keys.size());
    size_t s = slot(k);
    for (; idx[s] >= 0; s = (s + 1) & mask)
      if (keys[s] == k) {
        inserted = false;
        return idx[s];
      }
    keys[s] = k;
    idx[s] = next;
    count++;
    inserted = true;
    return next;
  }

 private:
  std::vector<uint64_t> keys;
  std::vector<int> idx;
  size_t mask = 0, count = 0;
  int shift = 0;
  size_t slot(uint64_t k) const { return static_cast<size_t>((k * 0x9E3779B97F4A7C15ull) >> shift); }
  void rehash(size_t cap)
  {
    size_t c = 64;
    while (c < cap) c *= 2;
    std::vector<uint64_t> ok(std::move(keys));
    std::vector<int> oi(std::move(idx));
    keys.assign(c, 0);
    idx.assign(c, -1);
    mask = c - 1;
    shift = 64 - __builtin_ctzll(c);
    count = 0;
    for (size_t s = 0; s < oi.size(); s++)
      if (oi[s] >= 0) {
        size_t t = slot(ok[s]);
        while (idx[t] >= 0) t = (t + 1) & mask;
        keys[t] = ok[s];
        idx[t] = oi[s];
        count++;
      }
  }
};
}    // namespace

double relative_displacement_bound(const DisplacementSource &src, double L)
{
  const int n = src.nlocal + src.nghost;
  if (n <= 0) return 0.0;
  const double inv = 1.0 / L;
  CellIndex index(static_cast<size_t>(n) / 4 + 16);
  std::vector<Cell> cells;
  uint64_t last = ~uint64_t(0);
  int at = -1;    // the cell of the previous particle: neighbours in memory share cells
  auto add = [&](const double *x, const double *d, double dh) {
    const int64_t ix = coord(x[0], inv), iy = coord(x[1], inv), iz = coord(x[2], inv);
    const uint64_t k = key(ix, iy, iz);
    if (k != last) {
      bool fresh;
      at = index.insert(k, static_cast<int>(cells.size()), fresh);
      last = k;
      if (fresh) {
        cells.push_back({ix, iy, iz, {d[0], d[1], d[2]}, {d[0], d[1], d[2]}, std::fmax(dh, 0.0)});
        return;
      }
    }
    Cell &c = cells[at];
    for (int q = 0; q < 3; q++) {
      c.lo[q] = std::fmin(c.lo[q], d[q]);
      c.hi[q] = std::fmax(c.hi[q], d[q]);
    }
    c.dh = std::fmax(c.dh, dh);
  };
  for (int i = 0; i < src.nlocal; i++) {
    const double *x = src.x[i], *xh = src.xhold[i];
    const double d[3] = {x[0] - xh[0], x[1] - xh[1], x[2] - xh[2]};
    add(x, d, src.h[i] - src.hhold[i]);
  }
  for (int g = 0; g < src.nghost; g++) {
    const double *r = src.ghost_records + static_cast<size_t>(RENEIGH_RECORD) * g;
    add(r, r + 3, r[6]);
  }
  // the bound of a pair of cells is symmetric in the two: each pair once (a cell with itself
  // and with the 13 neighbours after it in (x, y, z) order)
  double worst = 0.0;
  for (const Cell &a : cells)
    for (int dx = 0; dx <= 1; dx++)
      for (int dy = (dx ? -1 : 0); dy <= 1; dy++)
        for (int dz = (dx || dy ? -1 : 0); dz <= 1; dz++) {
          const int j = index.find(key(a.ix + dx, a.iy + dy, a.iz + dz));
          if (j < 0) continue;
          const Cell &b = cells[j];
          double d2 = 0.0;
          for (int k = 0; k < 3; k++) {
            const double span = std::fmax(a.hi[k], b.hi[k]) - std::fmin(a.lo[k], b.lo[k]);
            d2 += span * span;
          }
          worst = std::fmax(worst, std::sqrt(d2) + a.dh + b.dh);
        }
  return worst;
}

}    // namespace PyroSPH
