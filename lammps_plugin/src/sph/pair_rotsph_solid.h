// pyrotsph: pair style rotsph/solid — the SPH derivatives of a solid body.
// One neighbour loop for the velocity gradient (with the correction tensor), the
// stress-divergence accelerations, artificial viscosity/stress and heating (two loops, gradient
// first, with Balsara's switch). Optional terms are template parameters of the loops, so a term
// that is switched off is not in the compiled loop.
// `shear_pairs body` (OpenSPH's "sum only undamaged"): the shear terms (velocity gradient for
// Hooke's law, correction tensor, deviatoric stress divergence) are summed only over pairs of one
// body (atom type) whose particles both carry shear strength; pressure and AV act on every pair.
#ifndef PYROTSPH_PAIR_ROTSPH_SOLID_H
#define PYROTSPH_PAIR_ROTSPH_SOLID_H

#include "material.h"
#include "pair_forces.h"
#include "pair_list.h"
#include "pair.h"
#include "state.h"

#include <cstdint>
#include <vector>

namespace LAMMPS_NS {

class PairRotSPHSolid : public Pair {
 public:
  PairRotSPHSolid(class LAMMPS *);
  ~PairRotSPHSolid() override;
  void compute(int, int) override;
  void settings(int, char **) override;
  void coeff(int, char **) override;
  void init_style() override;
  double init_one(int, int) override;
  int pack_forward_comm(int, int *, double *, int, int *) override;
  void unpack_forward_comm(int, int, double *) override;
  double memory_usage() override;
  void *extract(const char *, int &) override;

  // --- used by fix rotsph/integrate ---
  bool strength_on() const { return strength; }
  bool fracture_on() const { return fracture_active; }
  bool compatible_energy() const { return energy_compatible; }
  double h_cap() const { return hcap; }
  const PyroSPH::Material &material(int type) const { return mats[type]; }
  // Compatibly-differenced energy: after a kick of length dtk that took the velocities from
  // vold to the current ones, give each particle its share of the pairwise work (Owen 2014).
  // compatible_kick_final is the kick after the force evaluation: its one pass over the pairs
  // also keeps, per atom, what the next step's first kick (the same forces) needs, so that kick
  // makes no pass of its own unless something changed the velocities in between.
  void compatible_kick(double dtk, double **vold);
  void compatible_kick_final(double dtk, double **vold);

  PyroSPH::StateView state;    // per-atom arrays (refreshed every compute)

 protected:
  // settings (pair_style keywords)
  bool strength = true, correction = true, av = true, balsara = false, astress = false;
  bool energy_compatible = false;
  bool shear_body = true;        // shear_pairs body|all
  bool corr_identity = false;    // correction_fallback identity|pinv
  bool evolve_h = true;          // evolve_h yes|no (no: dh/dt = 0, as OpenSPH)
  bool hooke_rotation = true;    // hooke_rotation yes|no (Jaumann terms in Hooke's law)
  bool damage_h_initial = true;  // damage_h initial|current: h in c_g/(2h) at flaw assignment or now
  double av_alpha = 1.5, av_beta = 3.0;
  double as_eps = 0.3, as_n = 4.0, as_eta = 1.3;
  double hgrow = 2.0;    // neighbour reach = 2 * hgrow * max(h) at run start
  double hcap = 0.0;     // largest h the neighbour list can serve in this run [m]
  double pinv_tol = 1e-3;
  // list own|lammps: the pair list of pair_list.h (default), or LAMMPS's size list (the same
  // pairs, in another order; kept to compare against)
  bool own_list = true;
  PyroSPH::PairList plist;
  struct Pairs {
    int inum;
    const int *ilist, *numneigh;
    int *const *firstneigh;
  };
  Pairs pairs() const;
  // fracture (Benz & Asphaug, fracture.h): keyword `fracture yes|no`; active when on and flaws
  // exist (fix rotsph/flaws). Per type: Young's modulus and crack speed (0 = not brittle).
  bool fracture = true, fracture_active = false;
  std::vector<double> frac_E, frac_cg;

  std::vector<PyroSPH::Material> mats;    // indexed by atom type
  std::vector<int> has_mat;

  // per-atom scratch (local + ghost), sized nmax, for the terms in nmax_terms (scratch_terms())
  int nmax = 0, nmax_terms = -1;
  double *bals = nullptr;
  double *vol = nullptr;          // m / rho [m^3]: one division per atom, not per pair
  double **qstress = nullptr;    // sigma / rho^2 (Voigt 6)
  double **rstress = nullptr;    // artificial stress R (Voigt 6)
  double **msum = nullptr;       // correction-tensor sums (Voigt 6): local rows only (below)
  double **gsum = nullptr;       // velocity-gradient sums (9)
  double *deav = nullptr;        // AV heating
  // compatible energy, per local + ghost atom: v and delta = v - vold of the last final kick (6),
  // then (local atoms) its sums A = sum fp.(v_i - v_j) and B = sum fp.(delta_i - delta_j). The
  // rows are gsum's: the kicks run after one force evaluation and before the next, while the
  // gradient sums are dead (zeroed at the start of every compute, read only within it)
  double **kick_rows() const { return gsum; }
  bool kick_ready = false;    // A, B belong to the forces and velocities now held
  int kick_nlocal = 0;
  double kick_dtk = 0.0;      // the final kick's length [s]
  // shear_pairs body: -p/rho^2, "carries shear" flags (local + ghost, from the forwarded D, e and
  // the type), and the gradient (9) + correction (6) sums of the pairs left out of the shear sums
  double *pq = nullptr;
  int *shear = nullptr;    // body (type) if the particle carries shear, else -1
  double **xsum = nullptr;    // local rows only (below)
  // msum's and xsum's rows are read for local atoms only, so a ghost's share of a pair goes to
  // this sink instead: their ghost rows (a third to a half of nmax on 2 ranks) are never
  // touched and take no memory. (gsum's are: they are the kick rows, forwarded to ghosts.)
  double sink[15] = {};
  double *msum_row(int i, int nlocal) { return i < nlocal ? msum[i] : sink; }
  double *xsum_row(int i, int nlocal) { return i < nlocal ? xsum[i] : sink; }

  // compatible energy: pairwise forces of the last evaluation, in neighbour-list order
  PyroSPH::PairForces fpair_store;    // compatible energy: forces of the pairs within reach
  // one list row's entries within reach (loop_pairs): index, x_i - x_j, r^2, h_i + h_j
  struct ReachRow {
    std::vector<int> j;
    std::vector<double> dx, dy, dz, rsq, hsum;
    void fit(int n)
    {
      if ((int) j.size() >= n) return;
      j.resize(n);
      for (auto *a : {&dx, &dy, &dz, &rsq, &hsum}) a->resize(n);
    }
  } reach;
  // one bit per list entry, in list order: 1 if within reach (its force stored)
  std::vector<uint64_t> fpair_keep;
  bool kept(size_t e) const { return (fpair_keep[e >> 6] >> (e & 63)) & 1u; }

  int comm_mode = 0;
  enum { COMM_STATE = 1, COMM_BALSARA = 2, COMM_VBAR = 3, COMM_KICK = 4 };

  void allocate();
  // settings(): the pair_style keywords, by group (true: taken)
  bool switch_keyword(int narg, char **arg, int &i);
  bool viscosity_keyword(int narg, char **arg, int &i);
  bool scheme_keyword(int narg, char **arg, int &i);
  bool numerics_keyword(int narg, char **arg, int &i);
  int scratch_terms() const;
  void grow_scratch();
  void pointwise(int nall);
  template <int CORR, int BODY> void zero_gradient_sums(int nall);
  void correction_inverse(const double *M, double *C) const;
  void finish_gradient();
  void damage_rates();    // per local particle: d(D^(1/3))/dt (only when fracture is active)
  template <int GRAD, int FORCES, int CORR, int STRENGTH, int AV, int BALS, int ASTR, int COMPAT, int BODY>
  void loop_pairs();
  using LoopFn = void (PairRotSPHSolid::*)();
  template <int I> static void fill_table(LoopFn *t);
  // every pair within reach at the last force evaluation, in list order: pair(i, j, fp) with its
  // stored force fp[3], then done(i) after i's pairs (inlined into each kick's clones)
  template <class OnPair, class OnDone> inline void for_each_force_pair(OnPair &&pair, OnDone &&done);
  LoopFn pair_table[256];    // the compiled loop_pairs, by fill_table's index (null: never asked for)
};

}    // namespace LAMMPS_NS
#endif
