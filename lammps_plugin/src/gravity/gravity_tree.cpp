// pyrotsph: Barnes-Hut octree gravity (see gravity_tree.h for the formulas and docs/fix_rotsph_gravity.md).
#include "gravity_tree.h"
#include "hot.h"

#include "kernel.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

namespace PyroSPH {

// ---------------------------------------------------------------------------------------------
// Two homogeneous spheres (radii a, b, centres r apart). P(r) = <1/|x - y|> over both volumes:
//   r >= a + b:            P = 1/r                                   (shell theorem)
//   r <= A - B (A >= B):   P = (3 A^2 - r^2 - 3 B^2/5) / (2 A^3)    (B wholly inside A)
//   otherwise (overlap):   P = c_1/r + c0 + c1 r + c2 r^2 + c3 r^3 + c5 r^5, with
//     c_1 = (a-b)^4 (a^2 + 4ab + b^2) / (32 a^3 b^3),  c0 = 3/(4a) + 3/(4b) - 3a^2/(20b^3) - 3b^2/(20a^3),
//     c1 = 9 (a^2-b^2)^2 / (32 a^3 b^3),  c2 = -(1/a^3 + 1/b^3)/4,  c3 = 3 (a^2+b^2) / (32 a^3 b^3),
//     c5 = -1 / (160 a^3 b^3)
// (from averaging the potential of sphere a over the volume of sphere b). The three pieces join
// with continuous value and force. For B < 1e-4 A the overlap polynomial loses digits; there the
// small sphere is taken as a point in A (error O(B^2/A^2)).
namespace {
  constexpr double tiny_ratio = 1.0e-4;
}

double SpherePair::potential(double r, double a, double b)
{
  const double s = a + b;
  if (r >= s) return -1.0 / r;
  const double A = std::max(a, b), B = std::min(a, b);
  if (B < tiny_ratio * A) {
    if (r >= A) return -1.0 / r;
    return -(3.0 * A * A - r * r - 0.6 * B * B) / (2.0 * A * A * A);
  }
  if (r <= A - B) return -(3.0 * A * A - r * r - 0.6 * B * B) / (2.0 * A * A * A);
  const double a3 = a * a * a, b3 = b * b * b, ab3 = a3 * b3;
  const double d = a - b, d2 = d * d;
  const double cm1 = d2 * d2 * (a * a + 4.0 * a * b + b * b) / (32.0 * ab3);
  const double c0 = 0.75 / a + 0.75 / b - 0.15 * a * a / b3 - 0.15 * b * b / a3;
  const double e = a * a - b * b;
  const double c1 = 9.0 * e * e / (32.0 * ab3);
  const double c2 = -0.25 * (1.0 / a3 + 1.0 / b3);
  const double c3 = 3.0 * (a * a + b * b) / (32.0 * ab3);
  const double c5 = -1.0 / (160.0 * ab3);
  const double r2 = r * r;
  return -(cm1 / r + c0 + r * (c1 + r * (c2 + r * c3)) + c5 * r2 * r2 * r);
}

double SpherePair::force_over_r(double r, double a, double b)
{
  const double s = a + b;
  if (r >= s) return 1.0 / (r * r * r);
  const double A = std::max(a, b), B = std::min(a, b);
  if (B < tiny_ratio * A) {
    if (r >= A) return 1.0 / (r * r * r);
    return 1.0 / (A * A * A);
  }
  if (r <= A - B) return 1.0 / (A * A * A);
  const double a3 = a * a * a, b3 = b * b * b, ab3 = a3 * b3;
  const double d = a - b, d2 = d * d;
  const double cm1 = d2 * d2 * (a * a + 4.0 * a * b + b * b) / (32.0 * ab3);
  const double e = a * a - b * b;
  const double c1 = 9.0 * e * e / (32.0 * ab3);
  const double c2 = -0.25 * (1.0 / a3 + 1.0 / b3);
  const double c3 = 3.0 * (a * a + b * b) / (32.0 * ab3);
  const double c5 = -1.0 / (160.0 * ab3);
  const double r2 = r * r;
  // -P'(r)/r with P' = -c_1/r^2 + c1 + 2 c2 r + 3 c3 r^2 + 5 c5 r^4
  return cm1 / (r2 * r) - c1 / r - 2.0 * c2 - 3.0 * c3 * r - 5.0 * c5 * r2 * r;
}

// ---------------------------------------------------------------------------------------------
namespace {
  constexpr int KEY_BITS = 21;    // per dimension: 63-bit Morton keys

  inline uint64_t spread3(uint64_t v)
  {
    v &= 0x1fffffULL;
    v = (v | v << 32) & 0x1f00000000ffffULL;
    v = (v | v << 16) & 0x1f0000ff0000ffULL;
    v = (v | v << 8) & 0x100f00f00f00f00fULL;
    v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
    v = (v | v << 2) & 0x1249249249249249ULL;
    return v;
  }

  inline int child_of(uint64_t key, int level) { return (int) ((key >> (3 * (KEY_BITS - 1 - level))) & 7); }

  // f(b, e) for each child of the sorted keys [beg, end) at `level`: the runs of one child index
  template <class F> void for_children(int level, int beg, int end, const std::vector<uint64_t> &keys, F &&f)
  {
    int b = beg;
    while (b < end) {
      const int c = child_of(keys[b], level);
      const int e = (int) (std::partition_point(keys.begin() + b, keys.begin() + end,
                                                [&](uint64_t k) { return child_of(k, level) <= c; }) -
                           keys.begin());
      f(b, e);
      b = e;
    }
  }

  enum { SOFT_NONE = 0, SOFT_SPLINE = 1, SOFT_SPHERE = 2 };

  // Softened pair: g (force over r) and p (potential) per unit G m_j.
  template <int SOFT> inline void pair_kernel(double r2, double hi, double hj, double &g, double &p)
  {
    if (SOFT == SOFT_SPLINE) {
      const double hij = 0.5 * (hi + hj);
      if (r2 < 4.0 * hij * hij) {
        const double r = std::sqrt(r2);
        g = CubicSpline::force_over_r(r, hij);
        p = CubicSpline::potential(r, hij);
        return;
      }
    } else if (SOFT == SOFT_SPHERE) {
      const double s = hi + hj;
      if (r2 < s * s) {
        const double r = std::sqrt(r2);
        g = SpherePair::force_over_r(r, hi, hj);
        p = SpherePair::potential(r, hi, hj);
        return;
      }
    } else if (r2 == 0.0) {
      g = p = 0.0;
      return;
    }
    const double ir = 1.0 / std::sqrt(r2);
    g = ir * ir * ir;
    p = -ir;
  }
// give a vector's storage back (clear() keeps it)
template <class V> void drop(V &v) { V().swap(v); }
}    // namespace

GravityTree::GravityTree(const GravityTreeOptions &opt) : opt_(opt) {}

void GravityTree::release()
{
  for (auto *v : {&px_, &py_, &pz_, &pm_, &ph_, &tx_, &ty_, &tz_, &th_, &tax_, &tay_, &taz_, &tpp_}) drop(*v);
  drop(rank_of_);
  drop(keys_);
  drop(tid_);
  drop(boxes_);
  drop(nodes_);
  drop(mom_);
  drop(lm_);
  drop(lp_);
  drop(lx_);
  n_ = 0;
}

// Records of `stride` doubles: x y z m h key (see the header).
void GravityTree::load(int n, const double *rec, int stride)
{
  n_ = n;
  nodes_.clear();
  mom_.clear();
  px_.resize(n);
  py_.resize(n);
  pz_.resize(n);
  pm_.resize(n);
  ph_.resize(n);
  rank_of_.resize(n);
  if (n == 0) return;
  auto r = [&](int i) { return rec + (size_t) stride * i; };

  // bounding cube
  double lo[3], hi[3];
  for (int k = 0; k < 3; k++) lo[k] = hi[k] = r(0)[k];
  for (int i = 1; i < n; i++)
    for (int k = 0; k < 3; k++) {
      lo[k] = std::min(lo[k], r(i)[k]);
      hi[k] = std::max(hi[k], r(i)[k]);
    }
  double side = std::max(hi[0] - lo[0], std::max(hi[1] - lo[1], hi[2] - lo[2]));
  if (!(side > 0.0)) side = std::max(1.0, std::fabs(lo[0]));    // one point or all coincident
  side *= 1.0 + 1e-9;
  const double scale = (double) (1 << KEY_BITS) / side;
  const uint64_t kmax = (1u << KEY_BITS) - 1;

  struct Item {
    uint64_t key;
    int64_t tie;
    int idx;
  };
  std::vector<Item> items(n);
  for (int i = 0; i < n; i++) {
    uint64_t c[3];
    for (int k = 0; k < 3; k++) {
      const double f = (r(i)[k] - lo[k]) * scale;
      c[k] = std::min<uint64_t>(kmax, f > 0.0 ? (uint64_t) f : 0);
    }
    items[i].key = spread3(c[0]) << 2 | spread3(c[1]) << 1 | spread3(c[2]);
    items[i].tie = (int64_t) r(i)[5];
    items[i].idx = i;
  }
  std::sort(items.begin(), items.end(), [](const Item &a, const Item &b) {
    return a.key < b.key || (a.key == b.key && a.tie < b.tie);
  });
  keys_.resize(n);
  for (int s = 0; s < n; s++) {
    const int i = items[s].idx;
    keys_[s] = items[s].key;
    rank_of_[i] = s;
    px_[s] = r(i)[0];
    py_[s] = r(i)[1];
    pz_[s] = r(i)[2];
    pm_[s] = r(i)[3];
    ph_[s] = opt_.soft != Softening::None ? r(i)[4] : 0.0;
  }
  side_ = side;
}

void GravityTree::build_nodes()
{
  boxes_.clear();
  if (n_ == 0) return;
  // the nodes' arrays at their exact size (256 B a node, about one node per two particles): grown
  // by doubling, they held up to twice that, and the old and the new copy while they regrew
  const size_t nn = count_nodes(0, 0, n_, keys_);
  nodes_.reserve(nn);
  mom_.reserve(nn);
  boxes_.reserve(nn);
  make_node(0, 0, n_, keys_, side_);
  std::vector<uint64_t>().swap(keys_);    // the nodes hold the cells now
  stats_.nnodes = (int) nodes_.size();
}

// Depth-first: a node's first child is the next node, `next` skips its subtree. Chains of
// single children are collapsed (the node gets the smallest cube that still holds its particles
// on the octree grid).
int GravityTree::make_node(int level, int beg, int end, const std::vector<uint64_t> &keys, double side)
{
  const int leaf_size = std::max(1, opt_.leaf_size);
  while (end - beg > leaf_size && level < KEY_BITS && child_of(keys[beg], level) == child_of(keys[end - 1], level)) {
    level++;
    side *= 0.5;
  }
  const int idx = (int) nodes_.size();
  nodes_.emplace_back();
  mom_.emplace_back();
  boxes_.emplace_back();
  WalkNode nd{};
  nd.pbeg = beg;
  nd.pend = end;
  nd.leaf = (end - beg <= leaf_size || level >= KEY_BITS) ? 1 : 0;
  Moments mo{};
  moments(nd, mo, side);
  nodes_[idx] = nd;
  mom_[idx] = mo;
  make_box(idx);
  if (!nd.leaf)
    for_children(level, beg, end, keys, [&](int b, int e) { make_node(level + 1, b, e, keys, 0.5 * side); });
  nodes_[idx].next = (int) nodes_.size();
  return idx;
}

// The number of nodes make_node makes for the same range (the same splits, nothing computed).
size_t GravityTree::count_nodes(int level, int beg, int end, const std::vector<uint64_t> &keys) const
{
  const int leaf_size = std::max(1, opt_.leaf_size);
  while (end - beg > leaf_size && level < KEY_BITS && child_of(keys[beg], level) == child_of(keys[end - 1], level))
    level++;
  size_t count = 1;
  if (end - beg <= leaf_size || level >= KEY_BITS) return count;
  for_children(level, beg, end, keys, [&](int b, int e) { count += count_nodes(level + 1, b, e, keys); });
  return count;
}

void GravityTree::make_box(int idx)
{
  const int beg = nodes_[idx].pbeg, end = nodes_[idx].pend;
  Box &g = boxes_[idx];
  double lo[3] = {px_[beg], py_[beg], pz_[beg]}, hi[3] = {lo[0], lo[1], lo[2]};
  g.hmin = g.hmax = ph_[beg];
  for (int j = beg; j < end; j++) {
    const double p[3] = {px_[j], py_[j], pz_[j]};
    for (int k = 0; k < 3; k++) {
      lo[k] = std::min(lo[k], p[k]);
      hi[k] = std::max(hi[k], p[k]);
    }
    g.hmin = std::min(g.hmin, ph_[j]);
    g.hmax = std::max(g.hmax, ph_[j]);
  }
  for (int k = 0; k < 3; k++) {
    g.c[k] = 0.5 * (lo[k] + hi[k]);
    g.half[k] = 0.5 * (hi[k] - lo[k]);
  }
}

void GravityTree::moments(WalkNode &nd, Moments &mo, double side) const
{
  double M = 0, cx = 0, cy = 0, cz = 0, hmax = 0;
  for (int j = nd.pbeg; j < nd.pend; j++) {
    M += pm_[j];
    cx += pm_[j] * px_[j];
    cy += pm_[j] * py_[j];
    cz += pm_[j] * pz_[j];
    hmax = std::max(hmax, ph_[j]);
  }
  if (M > 0.0) {
    cx /= M;
    cy /= M;
    cz /= M;
  } else {    // massless node: geometric mean position (it exerts nothing anyway)
    const double w = 1.0 / (nd.pend - nd.pbeg);
    cx = cy = cz = 0.0;
    for (int j = nd.pbeg; j < nd.pend; j++) {
      cx += w * px_[j];
      cy += w * py_[j];
      cz += w * pz_[j];
    }
  }
  double r2max = 0;
  double *q = mo.q, *o = mo.o;
  for (int j = nd.pbeg; j < nd.pend; j++) {
    const double x = px_[j] - cx, y = py_[j] - cy, z = pz_[j] - cz, m = pm_[j];
    const double r2 = x * x + y * y + z * z;
    r2max = std::max(r2max, r2);
    if (opt_.order >= 2) {
      q[0] += m * (3 * x * x - r2);
      q[1] += m * (3 * y * y - r2);
      q[2] += m * (3 * z * z - r2);
      q[3] += m * 3 * x * y;
      q[4] += m * 3 * x * z;
      q[5] += m * 3 * y * z;
    }
    if (opt_.order >= 3) {
      const double t = 3 * r2;
      o[0] += m * (15 * x * x * x - 3 * t * x);    // xxx: 15x^3 - 9 r^2 x
      o[1] += m * (15 * y * y * y - 3 * t * y);
      o[2] += m * (15 * z * z * z - 3 * t * z);
      o[3] += m * (15 * x * x * y - t * y);       // xxy
      o[4] += m * (15 * x * x * z - t * z);       // xxz
      o[5] += m * (15 * x * y * y - t * x);       // xyy
      o[6] += m * (15 * y * y * z - t * z);       // yyz
      o[7] += m * (15 * x * z * z - t * x);       // xzz
      o[8] += m * (15 * y * z * z - t * y);       // yzz
      o[9] += m * 15 * x * y * z;                 // xyz
    }
  }
  nd.cx = cx;
  nd.cy = cy;
  nd.cz = cz;
  nd.mass = M;
  const double s = side / opt_.theta;
  nd.open2 = s * s;
  nd.rsoft = std::sqrt(r2max) + hmax;
}

// One target: stackless depth-first walk.
template <int ORDER, int SOFT>
PYROTSPH_HOT void GravityTree::walk(double x, double y, double z, double ht, int skip, int start, int end, double acc[3],
                       double *pot, long long &nn, long long &np) const
{
  double ax = 0, ay = 0, az = 0, ph = 0;
  const WalkNode *nodes = nodes_.data();
  const Moments *mom = mom_.data();
  const double *PX = px_.data(), *PY = py_.data(), *PZ = pz_.data(), *PM = pm_.data(), *PH = ph_.data();
  int n = start;
  while (n < end) {
    const WalkNode &nd = nodes[n];
    const double dx = x - nd.cx, dy = y - nd.cy, dz = z - nd.cz;
    const double r2 = dx * dx + dy * dy + dz * dz;
    const double rs = nd.rsoft + ht;
    if (r2 > nd.open2 && r2 > rs * rs) {
      // multipole
      const double ir2 = 1.0 / r2, ir = std::sqrt(ir2);
      const double ir3 = ir * ir2;
      const double M = nd.mass;
      double fr = -M * ir3;    // coefficient of R in a/G
      double fx = 0, fy = 0, fz = 0;
      double p = -M * ir;
      if (ORDER >= 2) {
        const double *q = mom[n].q;
        const double qx = q[0] * dx + q[3] * dy + q[4] * dz;
        const double qy = q[3] * dx + q[1] * dy + q[5] * dz;
        const double qz = q[4] * dx + q[5] * dy + q[2] * dz;
        const double rqr = dx * qx + dy * qy + dz * qz;
        const double ir5 = ir3 * ir2, ir7 = ir5 * ir2;
        fx += qx * ir5;
        fy += qy * ir5;
        fz += qz * ir5;
        fr -= 2.5 * rqr * ir7;
        p -= 0.5 * rqr * ir5;
        if (ORDER >= 3) {
          const double *o = mom[n].o;
          const double xx = dx * dx, yy = dy * dy, zz = dz * dz, xy = dx * dy, xz = dx * dz, yz = dy * dz;
          const double ox = o[0] * xx + o[5] * yy + o[7] * zz + 2.0 * (o[3] * xy + o[4] * xz + o[9] * yz);
          const double oy = o[3] * xx + o[1] * yy + o[8] * zz + 2.0 * (o[5] * xy + o[9] * xz + o[6] * yz);
          const double oz = o[4] * xx + o[6] * yy + o[2] * zz + 2.0 * (o[9] * xy + o[7] * xz + o[8] * yz);
          const double orrr = dx * ox + dy * oy + dz * oz;
          const double ir9 = ir7 * ir2;
          fx += 0.5 * ox * ir7;
          fy += 0.5 * oy * ir7;
          fz += 0.5 * oz * ir7;
          fr -= (7.0 / 6.0) * orrr * ir9;
          p -= (1.0 / 6.0) * orrr * ir7;
        }
      }
      ax += fx + fr * dx;
      ay += fy + fr * dy;
      az += fz + fr * dz;
      ph += p;
      nn++;
      n = nd.next;
    } else if (nd.leaf) {
      for (int j = nd.pbeg; j < nd.pend; j++) {
        if (j == skip) continue;
        const double ex = x - PX[j], ey = y - PY[j], ez = z - PZ[j];
        const double s2 = ex * ex + ey * ey + ez * ez;
        double g, p;
        pair_kernel<SOFT>(s2, ht, PH[j], g, p);
        const double mg = PM[j] * g;
        ax -= mg * ex;
        ay -= mg * ey;
        az -= mg * ez;
        ph += PM[j] * p;
      }
      np += nd.pend - nd.pbeg;
      n = nd.next;
    } else {
      n++;
    }
  }
  acc[0] += ax;
  acc[1] += ay;
  acc[2] += az;
  *pot += ph;
}

void GravityTree::field(const double xt[3], double ht, int skip, double acc[3], double *pot) const
{
  long long nn = 0, np = 0;
  const int s = (int) opt_.soft;
  const int o = opt_.order;
  if (opt_.soft == Softening::None) ht = 0.0;
#define PYROTSPH_WALK(O, S) walk<O, S>(xt[0], xt[1], xt[2], ht, skip, 0, (int) nodes_.size(), acc, pot, nn, np)
  if (o == 0) {
    if (s == 0) PYROTSPH_WALK(0, 0);
    else if (s == 1) PYROTSPH_WALK(0, 1);
    else PYROTSPH_WALK(0, 2);
  } else if (o == 2) {
    if (s == 0) PYROTSPH_WALK(2, 0);
    else if (s == 1) PYROTSPH_WALK(2, 1);
    else PYROTSPH_WALK(2, 2);
  } else {
    if (s == 0) PYROTSPH_WALK(3, 0);
    else if (s == 1) PYROTSPH_WALK(3, 1);
    else PYROTSPH_WALK(3, 2);
  }
#undef PYROTSPH_WALK
  cnt_nodes_ += nn;
  cnt_pairs_ += np;
}

// Sort the cells of the subtrees in xin for a target box b (see gravity_tree.h): accepted by all
// (lm_), leaves opened by all (lp_), undecided (lx_), at this depth of the target walk.
PYROTSPH_HOT void GravityTree::classify(const Box &g, const std::vector<int> &xin, int depth)
{
  std::vector<int> &lm = lm_[depth], &lp = lp_[depth], &lx = lx_[depth];
  lm.clear();
  lp.clear();
  lx.clear();
  const WalkNode *nodes = nodes_.data();
  for (const int n0 : xin) {
    const int end = nodes[n0].next;
    int n = n0;
    while (n < end) {
      const WalkNode &nd = nodes[n];
      const double ex = std::fabs(nd.cx - g.c[0]), ey = std::fabs(nd.cy - g.c[1]), ez = std::fabs(nd.cz - g.c[2]);
      const double lx_ = std::max(0.0, ex - g.half[0]), ly = std::max(0.0, ey - g.half[1]),
                   lz = std::max(0.0, ez - g.half[2]);
      const double ux = ex + g.half[0], uy = ey + g.half[1], uz = ez + g.half[2];
      const double dmin2 = lx_ * lx_ + ly * ly + lz * lz, dmax2 = ux * ux + uy * uy + uz * uz;
      const double sa = nd.rsoft + g.hmax, so = nd.rsoft + g.hmin;
      if (dmin2 > nd.open2 && dmin2 > sa * sa) {
        lm.push_back(n);
        n = nd.next;
      } else if (dmax2 <= nd.open2 || dmax2 <= so * so) {
        if (nd.leaf) {
          lp.push_back(n);
          n = nd.next;
        } else
          n++;
      } else {
        lx.push_back(n);
        n = nd.next;
      }
    }
  }
}

namespace {
  // Multipole of one cell on nt targets (structure of arrays): the inner loop vectorises.
  template <int ORDER>
  inline void cell_on_targets(const GravityTree::WalkNode &nd, const GravityTree::Moments &mo, int nt,
                              const double *__restrict tx, const double *__restrict ty,
                              const double *__restrict tz, double *__restrict ax, double *__restrict ay,
                              double *__restrict az, double *__restrict pp)
  {
    const double cx = nd.cx, cy = nd.cy, cz = nd.cz, M = nd.mass;
    const double q0 = mo.q[0], q1 = mo.q[1], q2 = mo.q[2], q3 = mo.q[3], q4 = mo.q[4], q5 = mo.q[5];
    const double o0 = mo.o[0], o1 = mo.o[1], o2 = mo.o[2], o3 = mo.o[3], o4 = mo.o[4], o5 = mo.o[5],
                 o6 = mo.o[6], o7 = mo.o[7], o8 = mo.o[8], o9 = mo.o[9];
    for (int t = 0; t < nt; t++) {
      const double dx = tx[t] - cx, dy = ty[t] - cy, dz = tz[t] - cz;
      const double r2 = dx * dx + dy * dy + dz * dz;
      const double ir2 = 1.0 / r2, ir = std::sqrt(ir2), ir3 = ir * ir2;
      double fr = -M * ir3, fx = 0.0, fy = 0.0, fz = 0.0, p = -M * ir;
      if (ORDER >= 2) {
        const double qx = q0 * dx + q3 * dy + q4 * dz;
        const double qy = q3 * dx + q1 * dy + q5 * dz;
        const double qz = q4 * dx + q5 * dy + q2 * dz;
        const double rqr = dx * qx + dy * qy + dz * qz;
        const double ir5 = ir3 * ir2, ir7 = ir5 * ir2;
        fx = qx * ir5;
        fy = qy * ir5;
        fz = qz * ir5;
        fr -= 2.5 * rqr * ir7;
        p -= 0.5 * rqr * ir5;
        if (ORDER >= 3) {
          const double xx = dx * dx, yy = dy * dy, zz = dz * dz, xy = dx * dy, xz = dx * dz, yz = dy * dz;
          const double ox = o0 * xx + o5 * yy + o7 * zz + 2.0 * (o3 * xy + o4 * xz + o9 * yz);
          const double oy = o3 * xx + o1 * yy + o8 * zz + 2.0 * (o5 * xy + o9 * xz + o6 * yz);
          const double oz = o4 * xx + o6 * yy + o2 * zz + 2.0 * (o9 * xy + o7 * xz + o8 * yz);
          const double orrr = dx * ox + dy * oy + dz * oz;
          const double ir9 = ir7 * ir2;
          fx += 0.5 * ox * ir7;
          fy += 0.5 * oy * ir7;
          fz += 0.5 * oz * ir7;
          fr -= (7.0 / 6.0) * orrr * ir9;
          p -= (1.0 / 6.0) * orrr * ir7;
        }
      }
      ax[t] += fx + fr * dx;
      ay[t] += fy + fr * dy;
      az[t] += fz + fr * dz;
      pp[t] += p;
    }
  }

  // One source particle on nt targets. The spline kernel is evaluated without branches (all
  // pieces, then selected), so this loop vectorises too; the self pair (r = 0) gives no force
  // and is taken out of the potential by the caller.
  template <int SOFT>
  inline void particle_on_targets(double xj, double yj, double zj, double mj, double hj, int nt,
                                  const double *__restrict tx, const double *__restrict ty,
                                  const double *__restrict tz, const double *__restrict th,
                                  double *__restrict ax, double *__restrict ay, double *__restrict az,
                                  double *__restrict pp)
  {
    for (int t = 0; t < nt; t++) {
      const double ex = tx[t] - xj, ey = ty[t] - yj, ez = tz[t] - zj;
      const double r2 = ex * ex + ey * ey + ez * ez;
      double g, p;
      if constexpr (SOFT == SOFT_SPHERE) {
        pair_kernel<SOFT_SPHERE>(r2, th[t], hj, g, p);
      } else {
        const double r = std::sqrt(r2);
        const double nz = r2 > 0.0 ? 1.0 : 0.0;    // 0 for the self pair (or coincident atoms)
        const double ir = nz / (r + (1.0 - nz));
        const double ir3 = ir * ir * ir;
        g = ir3;
        p = -ir;
        if constexpr (SOFT == SOFT_SPLINE) {
          const double hij = 0.5 * (th[t] + hj), ih = 1.0 / hij, ih3 = ih * ih * ih;
          const double q = r * ih, q2 = q * q, q3 = q2 * q;
          const double g1 = ih3 * (4.0 / 3.0 - 1.2 * q2 + 0.5 * q3);
          const double p1 = ih * (2.0 / 3.0 * q2 - 0.3 * q2 * q2 + 0.1 * q2 * q3 - 1.4);
          const double g2 = ih3 * (8.0 / 3.0 - 3.0 * q + 1.2 * q2 - q3 / 6.0) - ir3 / 15.0;
          const double p2 = ih * (4.0 / 3.0 * q2 - q3 + 0.3 * q2 * q2 - q2 * q3 / 30.0 - 1.6) + ir / 15.0;
          // blend by weights rather than branches (every piece is finite, also at r = 0)
          const double w1 = q < 1.0 ? 1.0 : 0.0, w12 = q < 2.0 ? 1.0 : 0.0, w2 = w12 - w1;
          g = w1 * g1 + w2 * g2 + (1.0 - w12) * g;
          p = w1 * p1 + w2 * p2 + (1.0 - w12) * p;
        }
      }
      const double mg = mj * g;
      ax[t] -= mg * ex;
      ay[t] -= mg * ey;
      az[t] -= mg * ez;
      pp[t] += mj * p;
    }
  }
}    // namespace

// Target cell tn holds the targets t0..t1-1 (tree order); xin: cells still undecided for them.
template <int ORDER, int SOFT>
PYROTSPH_HOT void GravityTree::descend(int tn, int t0, int t1, const std::vector<int> &xin, int depth)
{
  if (t0 >= t1) return;
  classify(boxes_[tn], xin, depth);
  const int nt = t1 - t0;
  double *ax = tax_.data() + t0, *ay = tay_.data() + t0, *az = taz_.data() + t0, *pp = tpp_.data() + t0;
  const double *tx = tx_.data() + t0, *ty = ty_.data() + t0, *tz = tz_.data() + t0, *th = th_.data() + t0;
  const int *tid = tid_.data() + t0;
  for (const int n : lm_[depth]) cell_on_targets<ORDER>(nodes_[n], mom_[n], nt, tx, ty, tz, ax, ay, az, pp);
  long long np = 0, nn = (long long) lm_[depth].size() * nt;
  for (const int n : lp_[depth]) {
    const WalkNode &nd = nodes_[n];
    for (int j = nd.pbeg; j < nd.pend; j++)
      particle_on_targets<SOFT>(px_[j], py_[j], pz_[j], pm_[j], ph_[j], nt, tx, ty, tz, th, ax, ay, az, pp);
    np += (long long) (nd.pend - nd.pbeg) * nt;
    // a target's own pair (r = 0): no force; take its potential out again (none: it is zero)
    if (nd.pend > tid[0] && nd.pbeg <= tid[nt - 1])
      for (int t = 0; t < nt; t++) {
        const int s = tid[t];
        if (s >= nd.pbeg && s < nd.pend) {
          if (SOFT == SOFT_SPLINE) pp[t] -= pm_[s] * CubicSpline::potential(0.0, ph_[s]);
          else if (SOFT == SOFT_SPHERE) pp[t] -= pm_[s] * SpherePair::potential(0.0, ph_[s], ph_[s]);
          np--;
        }
      }
  }
  const std::vector<int> &lx = lx_[depth];
  if (!lx.empty()) {
    if (nodes_[tn].leaf) {    // the rest target by target
      for (int t = 0; t < nt; t++) {
        double acc[3] = {0.0, 0.0, 0.0}, pot = 0.0;
        for (const int n : lx) walk<ORDER, SOFT>(tx[t], ty[t], tz[t], th[t], tid[t], n, nodes_[n].next, acc, &pot, nn, np);
        ax[t] += acc[0];
        ay[t] += acc[1];
        az[t] += acc[2];
        pp[t] += pot;
      }
      cnt_split_ += (long long) lx.size() * nt;
    } else {
      int c = tn + 1, a = t0;
      const int end = nodes_[tn].next;
      while (c < end) {
        const int pe = nodes_[c].pend;
        int b = a;
        while (b < t1 && tid_[b] < pe) b++;
        descend<ORDER, SOFT>(c, a, b, lx, depth + 1);
        a = b;
        c = nodes_[c].next;
      }
    }
  }
  cnt_nodes_ += nn;
  cnt_pairs_ += np;
}

void GravityTree::field_at_sources(int n, const int *idx, std::vector<double> &acc, std::vector<double> &pot,
                                   bool lean)
{
  std::vector<std::pair<int, int>> order(n);
  for (int k = 0; k < n; k++) order[k] = {rank_of_[idx[k]], k};
  std::sort(order.begin(), order.end());
  cnt_nodes_ = cnt_pairs_ = cnt_split_ = 0;
  for (auto *v : {&tx_, &ty_, &tz_, &th_, &tax_, &tay_, &taz_, &tpp_}) v->assign(n, 0.0);
  tid_.resize(n);
  // one set of lists per depth of the target walk (the tree is at most KEY_BITS + 1 deep); sized
  // before the walk, as deeper levels read the lists of shallower ones
  lm_.resize(KEY_BITS + 2);
  lp_.resize(KEY_BITS + 2);
  lx_.resize(KEY_BITS + 2);
  for (int t = 0; t < n; t++) {
    const int s = order[t].first;
    tx_[t] = px_[s];
    ty_[t] = py_[s];
    tz_[t] = pz_[s];
    th_[t] = ph_[s];
    tid_[t] = s;
  }
  if (n > 0 && !nodes_.empty()) {
    const std::vector<int> root = {0};
    const int so = (int) opt_.soft, o = opt_.order;
#define PYROTSPH_EVAL(O, S) descend<O, S>(0, 0, n, root, 0)
    if (o == 0) {
      if (so == 0) PYROTSPH_EVAL(0, 0);
      else if (so == 1) PYROTSPH_EVAL(0, 1);
      else PYROTSPH_EVAL(0, 2);
    } else if (o == 2) {
      if (so == 0) PYROTSPH_EVAL(2, 0);
      else if (so == 1) PYROTSPH_EVAL(2, 1);
      else PYROTSPH_EVAL(2, 2);
    } else {
      if (so == 0) PYROTSPH_EVAL(3, 0);
      else if (so == 1) PYROTSPH_EVAL(3, 1);
      else PYROTSPH_EVAL(3, 2);
    }
#undef PYROTSPH_EVAL
  }
  if (lean) {
    for (auto *v : {&tx_, &ty_, &tz_, &th_}) drop(*v);
    drop(lm_);
    drop(lp_);
    drop(lx_);
  }
  acc.resize(3 * (size_t) n);
  pot.resize(n);
  for (int t = 0; t < n; t++) {
    const int k = order[t].second;
    acc[3 * k] = tax_[t];
    acc[3 * k + 1] = tay_[t];
    acc[3 * k + 2] = taz_[t];
    pot[k] = tpp_[t];
  }
  stats_.nodes_per_target = n ? (double) cnt_nodes_ / n : 0.0;
  stats_.pairs_per_target = n ? (double) cnt_pairs_ / n : 0.0;
  stats_.split_per_target = n ? (double) cnt_split_ / n : 0.0;
}

template <int SOFT>
void GravityTree::direct_one(double x, double y, double z, double ht, int skip, double acc[3], double *pot) const
{
  double ax = 0, ay = 0, az = 0, ph = 0;
  for (int j = 0; j < n_; j++) {
    if (j == skip) continue;
    const double ex = x - px_[j], ey = y - py_[j], ez = z - pz_[j];
    double g, p;
    pair_kernel<SOFT>(ex * ex + ey * ey + ez * ez, ht, ph_[j], g, p);
    const double mg = pm_[j] * g;
    ax -= mg * ex;
    ay -= mg * ey;
    az -= mg * ez;
    ph += pm_[j] * p;
  }
  acc[0] += ax;
  acc[1] += ay;
  acc[2] += az;
  *pot += ph;
}

void GravityTree::direct_at_sources(int n, const int *idx, double *acc, double *pot) const
{
  for (int k = 0; k < n; k++) {
    const int s = rank_of_[idx[k]];
    acc[3 * k] = acc[3 * k + 1] = acc[3 * k + 2] = 0.0;
    pot[k] = 0.0;
    if (opt_.soft == Softening::None) direct_one<SOFT_NONE>(px_[s], py_[s], pz_[s], 0.0, s, acc + 3 * k, pot + k);
    else if (opt_.soft == Softening::Spline)
      direct_one<SOFT_SPLINE>(px_[s], py_[s], pz_[s], ph_[s], s, acc + 3 * k, pot + k);
    else direct_one<SOFT_SPHERE>(px_[s], py_[s], pz_[s], ph_[s], s, acc + 3 * k, pot + k);
  }
}

}    // namespace PyroSPH
