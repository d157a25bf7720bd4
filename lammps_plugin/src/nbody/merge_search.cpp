// pyrotsph: fix rotsph/merge — the collision search: the candidate pairs of a step and their
// events. search list: the pairs of the size list (find_candidates); search swept: every rank
// gathers all live spheres (gather_live) and finds the pairs whose swept volumes over the step
// meet (swept_pairs). The decision for a pair is classify() (merge_rules.cpp). See
// fix_rotsph_merge.cpp and docs/fix_rotsph_merge.md.
#include "fix_rotsph_merge.h"

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "neigh_list.h"
#include "update.h"

#include <algorithm>
#include <type_traits>
#include <cmath>
#include <climits>
#include <cstdint>
#include <utility>
#include <vector>

using namespace LAMMPS_NS;
using namespace FixConst;
using PyroSPH::Sphere;
namespace hs = PyroSPH::hs;

// Candidate events of the pairs in the list (each local-ghost pair is seen by both owners).
void FixRotSPHMerge::find_candidates()
{
  cand.clear();
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  const tagint *tag = atom->tag;
  const double dt = update->dt;
  const int inum = list->inum;
  const int *ilist = list->ilist, *numneigh = list->numneigh;
  int **firstneigh = list->firstneigh;
  bigint npass = 0;
  for (int ii = 0; ii < inum; ii++) {
    const int i0 = ilist[ii];
    if (!(mask[i0] & groupbit)) continue;
    const int *jlist = firstneigh[i0];
    for (int jj = 0; jj < numneigh[i0]; jj++) {
      const int j0 = jlist[jj] & NEIGHMASK;
      if (!(mask[j0] & groupbit) || tag[j0] == tag[i0]) continue;
      const int i = tag[i0] < tag[j0] ? i0 : j0, j = i == i0 ? j0 : i0;    // i: lower ID
      const Sphere A = load(i), B = load(j);
      Cand c{i, j, 0.0, tag[i], tag[j], -1};
      bool pass = false;
      c.kind = classify(A, B, dt, c.tau, pass);
      if (pass && i < nlocal) npass++;
      if (c.kind >= 0) cand.push_back(c);
    }
  }
  n_pass_step = npass;
}

// ---------------------------------------------------------------------------------------------
// search swept

// Every rank gets all live spheres of the group, sorted by atom ID (the same array everywhere).
// Each rank writes its own spheres into gs where the all-gather puts them, and the all-gather
// moves whole records (no send or receive buffer: at 100k spheres on 2 ranks they held 24 MB
// per rank, a fifth of the N-body phase's peak).
void FixRotSPHMerge::gather_live()
{
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  double **x = atom->x, **v = atom->v, **w = atom->omega, **f = atom->f, **t = atom->torque;
  int nmine = 0;
  for (int i = 0; i < nlocal; i++)
    if (mask[i] & groupbit) nmine++;
  const int nprocs = comm->nprocs;
  gcounts.resize(nprocs);
  gdispls.resize(nprocs);
  MPI_Allgather(&nmine, 1, MPI_INT, gcounts.data(), 1, MPI_INT, world);
  long long total = 0;
  for (int p = 0; p < nprocs; p++) {
    gdispls[p] = (int) total;
    total += gcounts[p];
  }
  if (total > (long long) INT_MAX) error->all(FLERR, "fix rotsph/merge: too many spheres ({}) to gather", total);
  gs.resize((size_t) total);
  GSphere *mine = gs.data() + gdispls[comm->me];
  for (int i = 0, k = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    GSphere &g = mine[k++];
    g.tag = atom->tag[i];
    for (int c = 0; c < 3; c++) {
      g.x[c] = x[i][c];
      g.v[c] = v[i][c];
      g.w[c] = w[i][c];
      g.f[c] = f[i][c];
      g.t[c] = t[i][c];
    }
    g.m = atom->rmass[i];
    g.r = atom->radius[i];
    g.tev = -1.0;
    g.virt = false;
    g.partner = 0;
  }
  // one record = the struct's bytes (trivially copyable; the same build on every rank)
  static_assert(std::is_trivially_copyable<GSphere>::value, "GSphere is sent as bytes");
  MPI_Datatype rec;
  MPI_Type_contiguous((int) sizeof(GSphere), MPI_BYTE, &rec);
  MPI_Type_commit(&rec);
  MPI_Allgatherv(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, gs.data(), gcounts.data(), gdispls.data(), rec, world);
  MPI_Type_free(&rec);
  std::sort(gs.begin(), gs.end(), [](const GSphere &a, const GSphere &b) { return a.tag < b.tag; });
}

namespace {
// A box around a segment of a sphere's path (+ its radius); s: the sphere (index into gs).
struct Box {
  double lo[3], hi[3];
  int s;
};

// The uniform grid of the pair search: cells of size c from the low corner glo of all boxes.
struct Grid {
  double glo[3] = {INFINITY, INFINITY, INFINITY}, ghi[3] = {-INFINITY, -INFINITY, -INFINITY};
  double c = 0.0;
  long long cell(double y, int k) const { return (long long) std::floor((y - glo[k]) / c); }
};

bool boxes_meet(const Box &a, const Box &b)
{
  for (int k = 0; k < 3; k++)
    if (a.lo[k] > b.hi[k] || b.lo[k] > a.hi[k]) return false;
  return true;
}

// The number of segments no longer than seg of the path of a sphere with velocity v over dt.
int path_segments(const double *v, double dt, double seg)
{
  const double L = std::sqrt(hs::dot(v, v)) * dt;
  return L > seg ? (int) std::min(std::ceil(L / seg), 100000.0) : 1;
}

// The boxes of the path x + v t, t in [0, dt], of sphere s (radius r), cut into segments no longer
// than seg; the grid's bounds grow to hold them.
void path_boxes(const double *x, const double *v, double r, int s, double dt, double seg,
                std::vector<Box> &box, Grid &grid)
{
  const int ns = path_segments(v, dt, seg);
  for (int q = 0; q < ns; q++) {
    const double t0 = dt * q / ns, t1 = dt * (q + 1) / ns;
    Box b;
    b.s = s;
    for (int k = 0; k < 3; k++) {
      const double a0 = x[k] + v[k] * t0, a1 = x[k] + v[k] * t1;
      b.lo[k] = std::fmin(a0, a1) - r;
      b.hi[k] = std::fmax(a0, a1) + r;
      grid.glo[k] = std::fmin(grid.glo[k], b.lo[k]);
      grid.ghi[k] = std::fmax(grid.ghi[k], b.hi[k]);
    }
    box.push_back(b);
  }
}

// (cell key, box) of every cell each box touches, sorted by key; boxes that would cover too many
// cells go to huge instead.
void grid_entries(const std::vector<Box> &box, const Grid &grid, std::vector<std::pair<uint64_t, int>> &ent,
                  std::vector<int> &huge)
{
  constexpr long long MAXCELLS = 4096;
  const int nb = (int) box.size();
  auto cells = [&](int b, long long *lo, long long *hi) {
    long long nc = 1;
    for (int k = 0; k < 3; k++) {
      lo[k] = grid.cell(box[b].lo[k], k);
      hi[k] = grid.cell(box[b].hi[k], k);
      nc *= hi[k] - lo[k] + 1;
    }
    return nc;
  };
  // the entries at their exact count (16 B each, 1-8 a box): grown by doubling, they held up to
  // twice that, and the old and the new copy while they regrew (the N-body phase's peak at 100k)
  size_t total = 0;
  for (int b = 0; b < nb; b++) {
    long long lo[3], hi[3];
    const long long nc = cells(b, lo, hi);
    if (nc <= MAXCELLS) total += (size_t) nc;
  }
  ent.reserve(total);
  for (int b = 0; b < nb; b++) {
    long long lo[3], hi[3];
    const long long nc = cells(b, lo, hi);
    if (nc > MAXCELLS) {
      huge.push_back(b);
      continue;
    }
    for (long long ix = lo[0]; ix <= hi[0]; ix++)
      for (long long iy = lo[1]; iy <= hi[1]; iy++)
        for (long long iz = lo[2]; iz <= hi[2]; iz++)
          ent.emplace_back((uint64_t) ix | ((uint64_t) iy << 21) | ((uint64_t) iz << 42), b);
  }
  std::sort(ent.begin(), ent.end());
}

// The pair of spheres of boxes a and b (lower index first), unless both are the same sphere's.
void add_pair(const std::vector<Box> &box, int a, int b, std::vector<std::pair<int, int>> &out)
{
  const int sa = box[a].s, sb = box[b].s;
  if (sa != sb) out.emplace_back(std::min(sa, sb), std::max(sa, sb));
}

// The meeting boxes that share a cell, each pair once (in the cell of the low corner of their
// intersection); tested counts the pairs of boxes tested.
void cell_pairs(const std::vector<std::pair<uint64_t, int>> &ent, const std::vector<Box> &box, const Grid &grid,
                std::vector<std::pair<int, int>> &out, double &tested)
{
  const size_t ne = ent.size();
  for (size_t e0 = 0; e0 < ne;) {
    size_t e1 = e0;
    while (e1 < ne && ent[e1].first == ent[e0].first) e1++;
    const uint64_t key = ent[e0].first;
    const long long kc[3] = {(long long) (key & 0x1FFFFF), (long long) ((key >> 21) & 0x1FFFFF),
                             (long long) (key >> 42)};
    for (size_t p = e0; p < e1; p++)
      for (size_t q = p + 1; q < e1; q++) {
        const Box &A = box[ent[p].second], &B = box[ent[q].second];
        if (A.s == B.s) continue;
        tested += 1.0;
        if (!boxes_meet(A, B)) continue;
        // report once: in the cell of the low corner of the intersection
        bool here = true;
        for (int k = 0; k < 3 && here; k++) here = grid.cell(std::fmax(A.lo[k], B.lo[k]), k) == kc[k];
        if (here) add_pair(box, ent[p].second, ent[q].second, out);
      }
    e0 = e1;
  }
}

// The huge boxes tested against all boxes directly (huge-huge pairs once, from the lower index).
void huge_pairs(const std::vector<int> &huge, const std::vector<Box> &box, std::vector<std::pair<int, int>> &out,
                double &tested)
{
  const int nb = (int) box.size();
  for (size_t h = 0; h < huge.size(); h++) {
    const int a = huge[h];
    for (int b = 0; b < nb; b++) {
      if (b == a || box[b].s == box[a].s) continue;
      if (std::binary_search(huge.begin(), huge.end(), b) && b < a) continue;
      tested += 1.0;
      if (boxes_meet(box[a], box[b])) add_pair(box, a, b, out);
    }
  }
}
}    // namespace

// Pairs whose swept volumes (a sphere moving on a straight line over the step) may meet. Each
// path is cut into segments no longer than half a cell; a segment's box (+ radius) goes into
// every cell of a uniform grid (cell = 4 median radii) that it touches, and boxes sharing a cell
// are tested (each pair of boxes once: in the cell of the low corner of their intersection).
// The cost follows the number of spheres and the length of their own paths, not the fastest
// sphere's. Boxes that would cover too many cells (a body far larger than the rest) are tested
// against all boxes directly.
void FixRotSPHMerge::swept_pairs()
{
  gpairs.clear();
  const int n = (int) gs.size();
  search_pairs = search_prims = 0.0;
  if (n < 2) return;
  const double dt = update->dt;
  std::vector<double> rr(n);
  for (int j = 0; j < n; j++) rr[j] = gs[j].r;
  std::nth_element(rr.begin(), rr.begin() + n / 2, rr.end());
  Grid grid;
  grid.c = 4.0 * rr[n / 2];
  const double seg = 0.5 * grid.c;
  std::vector<Box> box;
  size_t nboxes = 0;
  for (int j = 0; j < n; j++) nboxes += (size_t) path_segments(gs[j].v, dt, seg);
  box.reserve(nboxes);
  for (int j = 0; j < n; j++) path_boxes(gs[j].x, gs[j].v, gs[j].r, j, dt, seg, box, grid);
  search_prims = (int) box.size();
  for (int k = 0; k < 3; k++)    // keys fit in 21 bits
    grid.c = std::fmax(grid.c, (grid.ghi[k] - grid.glo[k]) / 1.0e6);
  std::vector<std::pair<uint64_t, int>> ent;
  std::vector<int> huge;
  grid_entries(box, grid, ent, huge);
  double tested = 0.0;
  cell_pairs(ent, box, grid, gpairs, tested);
  huge_pairs(huge, box, gpairs, tested);
  std::sort(gpairs.begin(), gpairs.end());
  gpairs.erase(std::unique(gpairs.begin(), gpairs.end()), gpairs.end());
  search_pairs = tested;
}
