// pyrotsph: Barnes-Hut octree for self-gravity, with multipoles up to octupole and pairwise
// softening (SPH kernel or homogeneous spheres). Standalone: no LAMMPS and no MPI in here, so it
// can be tested and benchmarked on its own; fix rotsph/gravity gathers the particles and calls it.
//
// Everything is "per unit G": field() returns the acceleration a/G [kg/m^2] and the potential
// phi/G [kg/m]; multiply by G.
//
// Multipoles about a node's centre of mass c (y = x_j - c, R = x_target - c, M = sum m):
//   Q_ab  = sum m (3 y_a y_b - |y|^2 d_ab)                                  (traceless)
//   O_abc = sum m (15 y_a y_b y_c - 3 |y|^2 (y_a d_bc + y_b d_ac + y_c d_ab)) (traceless)
//   phi/G = -[ M/R + R.Q.R / (2 R^5) + O:RRR / (6 R^7) ]   (the dipole vanishes about c)
//   a/G   = -M R/R^3 + Q.R/R^5 - 5 (R.Q.R) R/(2 R^7) + (O:RR)/(2 R^7) - 7 (O:RRR) R/(6 R^9)
// Opening: a node of side s is used as a whole if s/d < theta (d = |R|, the classic criterion)
// AND the target lies outside every softening sphere of the node's particles
// (d > r_max + h_max + h_i, r_max = largest |y| in the node), so a multipole never stands in for
// a softened pair; otherwise it is opened (a leaf is summed directly).
//
// Evaluation at the sources themselves (field_at_sources) walks target cells and source cells
// together: for a target cell with bounding box B (and softening lengths in [hmin, hmax]) a
// source cell n is
//   accepted by every target in B if dmin(B, c_n)^2 > open2 and dmin > rsoft + hmax,
//   opened by every target in B   if dmax(B, c_n)^2 <= open2 or dmax <= rsoft + hmin,
//   undecided otherwise: then it is classified again for each child of the target cell, and
//   at a target leaf each target walks the undecided cells on its own.
// Accepted multipoles and the particles of opened leaves are applied to all targets of the cell
// in loops over targets that vectorise. Every target gets exactly the interactions of its own
// classic walk (the same forces, to round-off), and the order of the sums depends only on the
// tree, not on which targets are asked for (so the result is the same on any number of ranks).

#ifndef PYROTSPH_GRAVITY_TREE_H
#define PYROTSPH_GRAVITY_TREE_H

#include <cstddef>
#include <cstdint>
#include <vector>

namespace PyroSPH {

// Pairwise softening, with h the smoothing length (SPH) or the radius (spheres) of each particle.
enum class Softening {
  None,      // point masses, 1/r^2 (coincident distinct particles exert nothing)
  Spline,    // cubic-spline gravity kernel with h_ij = (h_i + h_j)/2: Newtonian beyond 2 h_ij
  Sphere     // exact mutual gravity of two homogeneous spheres of radii h_i, h_j: Newtonian
             // beyond h_i + h_j, smooth and finite in overlap, zero force at zero separation
};

// Mutual potential of two homogeneous spheres of radii a, b at separation r, per unit G m_i m_j:
// U = -G m_i m_j P(r). force_over_r = -P'(r)/r, so a_i = -G m_j force_over_r (x_i - x_j).
struct SpherePair {
  static double potential(double r, double a, double b);      // -P(r)
  static double force_over_r(double r, double a, double b);   // -P'(r)/r
};

struct GravityTreeOptions {
  double theta = 0.5;    // opening angle, > 0
  int order = 3;         // 0 monopole, 2 quadrupole, 3 octupole
  Softening soft = Softening::Spline;
  int leaf_size = 8;     // at most this many particles in a leaf
};

struct GravityStats {
  double nodes_per_target = 0;    // multipole interactions per target (last evaluation)
  double pairs_per_target = 0;    // direct pair interactions per target
  double split_per_target = 0;    // undecided cells per target (walked target by target)
  int nnodes = 0;
};

class GravityTree {
 public:
  explicit GravityTree(const GravityTreeOptions &opt = GravityTreeOptions());

  // Build over n sources, given as n records of `stride` (>= 6) doubles each: x y z [m], mass
  // [kg], softening length h [m] (ignored for Softening::None), and a key, an integer below 2^53
  // as a double, that breaks ties in the ordering (e.g. the atom ID), so the same set of
  // particles gives the same tree whatever order it comes in. fix rotsph/gravity gathers its
  // atoms as such records. The build takes two steps: load() sorts the records and copies what
  // the tree needs (it does not read rec again), build_nodes() makes the nodes. In between, the
  // caller may free the records: they and the nodes are then never held together (at 100k, 4.8
  // MB of the tree's 23 MB peak).
  void load(int n, const double *rec, int stride);
  void build_nodes();

  // Where source i (input order) sits in the tree's order (for self-exclusion in field()).
  int sorted_index(int i) const { return rank_of_[i]; }

  // Field of all sources at point xt, whose softening length is ht; skip is the tree-order
  // index of a source to leave out (the target itself) or -1. acc[3] += a/G, *pot += phi/G.
  void field(const double xt[3], double ht, int skip, double acc[3], double *pot) const;

  // Field at sources themselves: for each of the n input indices idx[k], acc[3k..] = a/G and
  // pot[k] = phi/G (self excluded); acc and pot are sized here. Targets are walked in tree order
  // for cache locality. lean: the targets' positions and the walk's lists are freed before acc
  // and pot are made, so that the two are never held together (at 100k on 1 rank, 3.2 MB of the
  // evaluation's peak); else they are kept for the next call.
  void field_at_sources(int n, const int *idx, std::vector<double> &acc, std::vector<double> &pot, bool lean);

  // Direct O(N^2) summation with the same softening (reference and small-N path).
  void direct_at_sources(int n, const int *idx, double *acc, double *pot) const;

  const GravityStats &stats() const { return stats_; }
  int size() const { return n_; }
  // Free the tree and its scratch (the stats stay); the next build starts anew.
  void release();
  const GravityTreeOptions &options() const { return opt_; }

  // Per-node data used by the walk (kept small: 64 bytes).
  struct WalkNode {
    double cx, cy, cz;     // centre of mass
    double open2;          // (s / theta)^2
    double rsoft;          // r_max + h_max (r_max alone without softening)
    int next;              // node to visit after this one when it is not opened
    int leaf;              // 1 = leaf
    int pbeg, pend;        // particle range (tree order)
    double mass;
  };
  struct Moments {
    double q[6];     // xx yy zz xy xz yz
    double o[10];    // xxx yyy zzz xxy xxz xyy yyz xzz yzz xyz
  };

 private:
  GravityTreeOptions opt_;
  int n_ = 0;
  // sources in tree order (structure of arrays)
  std::vector<double> px_, py_, pz_, pm_, ph_;
  std::vector<int> rank_of_;    // input index -> tree order
  struct Box {
    double c[3], half[3];    // bounding box of a cell's particles
    double hmin, hmax;       // range of their softening lengths
  };
  std::vector<Box> boxes_;    // per node
  // scratch of field_at_sources: targets in tree order, lists per depth of the target walk
  std::vector<double> tx_, ty_, tz_, th_, tax_, tay_, taz_, tpp_;
  std::vector<int> tid_;
  std::vector<std::vector<int>> lm_, lp_, lx_;
  std::vector<WalkNode> nodes_;
  std::vector<Moments> mom_;
  std::vector<uint64_t> keys_;    // Morton keys in tree order: from load() to build_nodes()
  double side_ = 0.0;             // the bounding cube's side [m]
  GravityStats stats_;
  mutable long long cnt_nodes_ = 0, cnt_pairs_ = 0, cnt_split_ = 0;

  int make_node(int level, int beg, int end, const std::vector<uint64_t> &keys, double side);
  size_t count_nodes(int level, int beg, int end, const std::vector<uint64_t> &keys) const;
  void make_box(int idx);
  void classify(const Box &b, const std::vector<int> &xin, int depth);
  template <int ORDER, int SOFT> void descend(int tn, int t0, int t1, const std::vector<int> &xin, int depth);
  void moments(WalkNode &nd, Moments &mo, double side) const;
  template <int ORDER, int SOFT> void walk(double x, double y, double z, double ht, int skip, int start,
                                           int end, double acc[3], double *pot, long long &nn, long long &np) const;
  template <int SOFT> void direct_one(double x, double y, double z, double ht, int skip, double acc[3],
                                      double *pot) const;
};

}    // namespace PyroSPH
#endif
