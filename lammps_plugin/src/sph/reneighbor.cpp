// pyrotsph: when the SPH neighbour list must be rebuilt (reneighbor.h).
#include "reneighbor.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <unordered_map>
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
}    // namespace

double relative_displacement_bound(const DisplacementSource &src, double L)
{
  const int n = src.nlocal + src.nghost;
  if (n <= 0) return 0.0;
  const double inv = 1.0 / L;
  std::unordered_map<uint64_t, int> index;
  index.reserve(static_cast<size_t>(n) / 4 + 16);
  std::vector<Cell> cells;
  uint64_t last = ~uint64_t(0);
  int at = -1;    // the cell of the previous particle: neighbours in memory share cells
  auto add = [&](const double *x, const double *d, double dh) {
    const int64_t ix = coord(x[0], inv), iy = coord(x[1], inv), iz = coord(x[2], inv);
    const uint64_t k = key(ix, iy, iz);
    if (k != last) {
      const auto it = index.emplace(k, static_cast<int>(cells.size()));
      at = it.first->second;
      last = k;
      if (it.second) {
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
          const auto it = index.find(key(a.ix + dx, a.iy + dy, a.iz + dz));
          if (it == index.end()) continue;
          const Cell &b = cells[it->second];
          double d2 = 0.0;
          for (int k = 0; k < 3; k++) {
            const double span = std::fmax(a.hi[k], b.hi[k]) - std::fmin(a.lo[k], b.lo[k]);
            d2 += span * span;
          }
          worst = std::fmax(worst, std::sqrt(d2) + a.dh + b.dh);
        }
  return worst;
}

bool ghosts_cover(int nlocal, const double *const *x, const double *const *xhold, const SubDomains &d,
                  double cutghost, double reach)
{
  if (d.nprocs <= 1) return true;
  const double *mine = d.box + 6 * d.me;
  // an atom at the slab's edge may or may not have been sent: count it as not sent
  const double sent = 0.999 * cutghost;
  const double need = reach * (1.0 + 1e-9);    // (round-off: an atom at the bound is not clear)
  for (int b = 0; b < d.nprocs; b++) {
    if (b == d.me) continue;
    const double *box = d.box + 6 * b, *out = d.out + static_cast<size_t>(d.stride) * b;
    // this rank's atoms were inside its own box at the build and moved by at most dmax_me:
    // clear of rank b along one side of one axis, all of them
    bool all_clear = false;
    for (int k = 0; k < 3 && !all_clear; k++)
      all_clear = box[k] - mine[3 + k] - d.dmax_me - out[k] > need ||
          mine[k] - box[3 + k] - d.dmax_me - out[3 + k] > need;
    if (all_clear) continue;
    for (int i = 0; i < nlocal; i++) {
      bool sent_here = true, clear = false;
      for (int k = 0; k < 3; k++) {
        if (box[k] - xhold[i][k] > sent) {    // below rank b along k by more than cutghost
          sent_here = false;
          clear = clear || box[k] - x[i][k] - out[k] > need;
        }
        if (xhold[i][k] - box[3 + k] > sent) {
          sent_here = false;
          clear = clear || x[i][k] - box[3 + k] - out[3 + k] > need;
        }
      }
      if (!sent_here && !clear) return false;
    }
  }
  return true;
}

}    // namespace PyroSPH
