// pyrotsph: pair style rotsph/solid (see docs/pair_rotsph_solid.md for the equations).
#include "pair_rotsph_solid.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "force.h"
#include "fracture.h"
#include "hot.h"
#include "kernel.h"
#include "memory.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "tensor.h"
#include "update.h"
#include "utils.h"

#include <algorithm>
#include <cmath>
#include <cstring>

using namespace LAMMPS_NS;
using namespace PyroSPH;

using Kernel = CubicSpline;

PairRotSPHSolid::PairRotSPHSolid(LAMMPS *lmp) : Pair(lmp)
{
  single_enable = 0;
  restartinfo = 0;
  one_coeff = 0;
  manybody_flag = 1;
  no_virial_fdotr_compute = 1;
  comm_forward = 16;
  // the reach of a pair is h_i + h_j (radius = h): `neighbor multi` with size collections
  // bins each h class on its own grid instead of every particle on the largest h's
  finitecutflag = 1;
  fill_table<255>(pair_table);
}

PairRotSPHSolid::~PairRotSPHSolid()
{
  if (allocated) {
    memory->destroy(setflag);
    memory->destroy(cutsq);
  }
  memory->destroy(vol);
  memory->destroy(bals);
  memory->destroy(qstress);
  memory->destroy(rstress);
  memory->destroy(msum);
  memory->destroy(gsum);
  memory->destroy(deav);
  memory->destroy(pq);
  memory->destroy(shear);
  memory->destroy(xsum);
}

// pair_table[I], I = strength | av << 1 | balsara << 2 | astress << 3 | compatible << 4 |
// body << 5 | grad << 6 | correction << 7: only the loops compute() can ask for are compiled
// (with Balsara the gradient runs on its own first, so grad = 0 and correction is not a parameter)
template <int I> void PairRotSPHSolid::fill_table(LoopFn *t)
{
  constexpr int BALS = (I >> 2) & 1, GRAD = (I >> 6) & 1, CORR = (I >> 7) & 1;
  if constexpr ((GRAD && !BALS) || (!GRAD && BALS && !CORR))
    t[I] = &PairRotSPHSolid::loop_pairs<GRAD, 1, CORR, (I & 1), (I >> 1) & 1, BALS, (I >> 3) & 1,
                                        (I >> 4) & 1, (I >> 5) & 1>;
  else
    t[I] = nullptr;
  if constexpr (I > 0) fill_table<I - 1>(t);
}

/* ---------------------------------------------------------------------- */

void PairRotSPHSolid::allocate()
{
  allocated = 1;
  const int n = atom->ntypes;
  memory->create(setflag, n + 1, n + 1, "pair:setflag");
  memory->create(cutsq, n + 1, n + 1, "pair:cutsq");
  for (int i = 0; i <= n; i++)
    for (int j = 0; j <= n; j++) setflag[i][j] = 0;
  mats.assign(n + 1, Material());
  has_mat.assign(n + 1, 0);
}


void PairRotSPHSolid::init_style()
{
  if (!atom->rmass_flag || !atom->radius_flag)
    error->all(FLERR, "pair_style rotsph/solid needs per-atom mass and radius (atom_style sphere); h is the radius");
  if (force->newton_pair)
    error->all(FLERR, "pair_style rotsph/solid needs 'newton off' (it uses a half list without reverse communication)");
  for (int i = 1; i <= atom->ntypes; i++)
    if (!has_mat[i]) error->all(FLERR, "pair_style rotsph/solid: atom type {} has no material (pair_coeff {} {} basalt ...)", i, i, i);
  if (energy_compatible && !strength) {
    // fine: compatible energy works for hydro too
  }
  StateView::ensure(lmp);
  state.refresh(lmp);
  kick_ready = false;    // a new run: atoms may have been deleted or reordered since

  // Default density: the material's reference density where none was set; sanity of h and m.
  const int nlocal = atom->nlocal;
  int bad = 0;
  tagint badtag = 0;
  for (int i = 0; i < nlocal; i++) {
    if (state.rho[i] <= 0.0) state.rho[i] = mats[atom->type[i]].rho0;
    if (!(atom->radius[i] > 0.0) || !(atom->rmass[i] > 0.0)) {
      bad = 1;
      badtag = atom->tag[i];
    }
  }
  int anybad;
  MPI_Allreduce(&bad, &anybad, 1, MPI_INT, MPI_MAX, world);
  if (anybad) error->all(FLERR, "pair_style rotsph/solid: every atom needs mass > 0 and h = radius > 0 (atom {} on some rank has not)", badtag);

  // Fracture: per type E and c_g (0 = not brittle); active only with flaws (fix rotsph/flaws).
  // Off, its derivatives are zeroed here once, and the per-step pass does not run at all.
  frac_E.assign(atom->ntypes + 1, 0.0);
  frac_cg.assign(atom->ntypes + 1, 0.0);
  bool brittle = false;
  for (int t = 1; t <= atom->ntypes; t++) {
    const Material &m = mats[t];
    // without shear modulus (e.g. rheology none) there is no Young's modulus: not brittle
    if (!m.fracture.enabled || !(m.young_modulus() > 0.0)) continue;
    frac_E[t] = m.young_modulus();
    frac_cg[t] = m.fracture.cg_frac * m.longitudinal_speed();
    brittle = true;
  }
  {
    int flag, cols;
    const bool have_flaws = atom->find_custom("nflaws", flag, cols) >= 0;
    fracture_active = fracture && brittle && have_flaws;
    if (fracture_active && damage_h_initial && atom->find_custom("h_flaw", flag, cols) < 0)
      error->all(FLERR, "pair_style rotsph/solid: damage_h initial needs the per-atom h at flaw "
                        "assignment 'd_h_flaw' (fix rotsph/flaws stores it; a data file must carry it "
                        "in the ROTSPH_FLAWS section), or use damage_h current");
    if (fracture && brittle && !have_flaws && comm->me == 0)
      error->warning(FLERR, "pair_style rotsph/solid: fracture yes but no flaws (fix rotsph/flaws): "
                            "damage will not grow");
  }
  if (!fracture_active)
    for (int i = 0; i < nlocal; i++) state.dD13[i] = state.dD[i] = 0.0;

  // Size list (pairs within h_i + h_j + skin), newton off: pairs with ghosts are computed on
  // both ranks, so nothing needs reverse communication and 1 and 2 ranks do the same sums.
  // With the own list (pair_list.h) LAMMPS keeps none: it still exchanges atoms and makes
  // ghosts at every rebuild (fix rotsph/integrate decides when), and compute() lists the pairs.
  if (!own_list) neighbor->add_request(this, NeighConst::REQ_SIZE | NeighConst::REQ_NEWTON_OFF);
}

PairRotSPHSolid::Pairs PairRotSPHSolid::pairs() const
{
  if (own_list) return {plist.inum(), plist.ilist(), plist.numneigh(), plist.firstneigh()};
  return {list->inum, list->ilist, list->numneigh, list->firstneigh};
}

// Neighbour reach: the ghost cutoff (and LAMMPS's bins, with `list lammps`) is fixed at run
// start, so it must cover h growth during the run. hcap = hgrow * max(h) is the largest h the
// integrator allows in this run.
double PairRotSPHSolid::init_one(int i, int j)
{
  if (!has_mat[i] || !has_mat[j])
    error->all(FLERR, "pair_style rotsph/solid: atom type {} has no material (pair_coeff {} {} basalt ...)",
               has_mat[i] ? j : i, has_mat[i] ? j : i, has_mat[i] ? j : i);
  double hmax = 0.0;
  for (int k = 0; k < atom->nlocal; k++) hmax = std::fmax(hmax, atom->radius[k]);
  double all;
  MPI_Allreduce(&hmax, &all, 1, MPI_DOUBLE, MPI_MAX, world);
  if (all <= 0.0) all = 1.0;    // no atoms yet
  hcap = hgrow * all;
  return 2.0 * hcap;
}

void *PairRotSPHSolid::extract(const char *str, int &dim)
{
  dim = 0;
  if (strcmp(str, "h_cap") == 0) return &hcap;
  return nullptr;
}

/* ---------------------------------------------------------------------- */

// Per-atom scratch for local + ghost atoms; a term that is off has none (its pointer stays null).
// Re-done when atoms outgrow it or the pair_style keywords change which terms are on.
int PairRotSPHSolid::scratch_terms() const
{
  // (the compatible-energy kicks have no scratch of their own: their rows are gsum's)
  return (balsara ? 1 : 0) | (astress ? 2 : 0) | (correction ? 4 : 0) | (av && !energy_compatible ? 8 : 0) |
      (shear_body && strength ? 32 : 0);
}

void PairRotSPHSolid::grow_scratch()
{
  const int terms = scratch_terms();
  if (atom->nmax <= nmax && terms == nmax_terms) return;
  nmax = std::max(nmax, atom->nmax);
  nmax_terms = terms;
  memory->destroy(vol);
  memory->destroy(bals);
  memory->destroy(qstress);
  memory->destroy(rstress);
  memory->destroy(msum);
  memory->destroy(gsum);
  memory->destroy(deav);
  memory->destroy(pq);
  memory->destroy(shear);
  memory->destroy(xsum);
  bals = deav = pq = nullptr;
  rstress = msum = xsum = nullptr;
  shear = nullptr;
  memory->create(vol, nmax, "rotsph:vol");
  memory->create(qstress, nmax, 6, "rotsph:q");
  memory->create(gsum, nmax, 9, "rotsph:g");
  if (terms & 1) memory->create(bals, nmax, "rotsph:balsara");
  if (terms & 2) memory->create(rstress, nmax, 6, "rotsph:r");
  if (terms & 4) memory->create(msum, nmax, 6, "rotsph:m");
  if (terms & 8) memory->create(deav, nmax, "rotsph:deav");
  if (terms & 32) {
    memory->create(pq, nmax, "rotsph:pq");
    memory->create(shear, nmax, "rotsph:shear");
    memory->create(xsum, nmax, 15, "rotsph:xsum");
  }
}

// EOS, effective stress and artificial stress of every local and ghost particle.
void PairRotSPHSolid::pointwise(int nall)
{
  const int *type = atom->type;
  const double *rmass = atom->rmass;
  for (int i = 0; i < nall; i++) {
    const Material &m = mats[type[i]];
    const double rho = state.rho[i], dmg = state.D[i];
    double p, c;
    m.eos.evaluate(rho, state.e[i], p, c);
    if (p < 0.0) p *= (1.0 - dmg);    // damaged material does not carry tension
    state.p[i] = p;    // (the state's own arrays, for ghosts too: no scratch copy)
    state.cs[i] = c;
    vol[i] = rmass[i] / rho;
    const double ir2 = 1.0 / (rho * rho);
    if (pq) pq[i] = -p * ir2;
    // carries shear strength: not fully damaged, not melted (von Mises Y > 0) — OpenSPH's
    // "stress reducing" factor > 0; ghosts get it from their forwarded D, e and type.
    // shear[i] = the body (atom type) if it does, else -1: a shear pair has shear[i] == shear[j] >= 0
    const bool carries = strength && m.rheology.has_strength() && dmg < 1.0 &&
        (m.rheology.kind != RheologyKind::VONMISES || m.rheology.yield(state.e[i], dmg) > 0.0);
    if (shear) shear[i] = carries ? type[i] : -1;
    double *q = qstress[i];
    if (strength && m.rheology.has_strength()) {
      // von Mises already limited S by (1-D) Y; a purely elastic solid loses S with damage.
      const double f = (m.rheology.kind == RheologyKind::ELASTIC) ? (1.0 - dmg) : 1.0;
      const double *S = state.S[i];
      q[XX] = (f * S[XX] - p) * ir2;
      q[YY] = (f * S[YY] - p) * ir2;
      q[ZZ] = (f * S[ZZ] - p) * ir2;
      q[XY] = f * S[XY] * ir2;
      q[XZ] = f * S[XZ] * ir2;
      q[YZ] = f * S[YZ] * ir2;
    } else {
      q[XX] = q[YY] = q[ZZ] = -p * ir2;
      q[XY] = q[XZ] = q[YZ] = 0.0;
    }
    if (astress) {
      // Monaghan (2000): a repulsive term for each tensile principal stress.
      double ev[3], V[3][3], r[3];
      sym_eigen(q, ev, V);
      bool any = false;
      for (int k = 0; k < 3; k++) {
        r[k] = (ev[k] > 0.0) ? -as_eps * ev[k] : 0.0;
        any |= ev[k] > 0.0;
      }
      if (any) sym_from_eigen(r, V, rstress[i]);
      else for (int k = 0; k < 6; k++) rstress[i][k] = 0.0;
    }
  }
}

// The gradient sums: the velocity gradient and (CORR) the correction tensor. BODY: pairs that may
// not carry shear (different bodies, or a particle without shear strength) go to xsum instead,
// so gsum/msum are the shear sums and gsum + xsum the sums over every pair.
template <int CORR, int BODY> void PairRotSPHSolid::zero_gradient_sums(int nall)
{
  const int nlocal = atom->nlocal;
  for (int i = 0; i < nall; i++)
    for (int k = 0; k < 9; k++) gsum[i][k] = 0.0;
  for (int i = 0; i < nlocal; i++) {
    if (CORR) for (int k = 0; k < 6; k++) msum[i][k] = 0.0;
    if (BODY) for (int k = 0; k < 15; k++) xsum[i][k] = 0.0;
  }
  for (double &s : sink) s = 0.0;
}

// C = M^-1, or where M is near-singular the pseudo-inverse (pinv) or the identity (OpenSPH:
// det M <= 0.01, Derivative.cpp).
void PairRotSPHSolid::correction_inverse(const double *M, double *C) const
{
  if (corr_identity) sym_inverse_or_identity(M, C, 0.01);
  else sym_inverse(M, C, pinv_tol);
}

namespace {
// L = G C (G general row-major, C symmetric Voigt)
inline void grad_times(const double *G, const double *C, double *L)
{
  const double Cf[9] = {C[XX], C[XY], C[XZ], C[XY], C[YY], C[YZ], C[XZ], C[YZ], C[ZZ]};
  for (int a = 0; a < 3; a++)
    for (int b = 0; b < 3; b++)
      L[3 * a + b] = G[3 * a] * Cf[b] + G[3 * a + 1] * Cf[3 + b] + G[3 * a + 2] * Cf[6 + b];
}
}    // namespace

// Per local particle: velocity gradient, continuity, dh/dt, Hooke, energy, Balsara factor.
// Ls (the shear gradient: Hooke, S:eps) comes from the shear sums; div v (continuity, p work,
// dh/dt, Balsara) from every pair, as OpenSPH's velocity divergence (EquationTerm.cpp).
void PairRotSPHSolid::finish_gradient()
{
  const int nlocal = atom->nlocal;
  const int *type = atom->type;
  const double *h = atom->radius;
  const bool body = shear_body && strength;
  for (int i = 0; i < nlocal; i++) {
    const Material &m = mats[type[i]];
    const double *G = gsum[i];
    const bool corr = correction && state.D[i] < 1.0;
    double Ls[9], La[9];
    double C[6];
    if (corr) {
      correction_inverse(msum[i], C);
      grad_times(G, C, Ls);
    } else {
      for (int k = 0; k < 9; k++) Ls[k] = G[k];    // identity correction (uncorrected SPH)
    }
    const double *L = Ls;    // the all-pairs gradient
    if (body) {
      const double *X = xsum[i];
      bool any = false;
      for (int k = 0; k < 15; k++) any |= (X[k] != 0.0);
      if (any) {
        double Ga[9];
        for (int k = 0; k < 9; k++) Ga[k] = G[k] + X[k];
        if (corr) {
          double Ma[6];
          for (int k = 0; k < 6; k++) Ma[k] = msum[i][k] + X[9 + k];
          correction_inverse(Ma, C);
          grad_times(Ga, C, La);
        } else {
          for (int k = 0; k < 9; k++) La[k] = Ga[k];
        }
        L = La;
      }
    }
    const double divv = L[0] + L[4] + L[8];
    const double rho = state.rho[i];
    state.divv[i] = divv;
    state.drho[i] = -rho * divv;
    state.dh[i] = evolve_h ? h[i] * divv / 3.0 : 0.0;
    double de = -state.p[i] * divv / rho;
    if (strength && m.rheology.has_strength()) {
      if (hooke_rotation) m.rheology.stress_rate<true>(Ls, state.S[i], state.dS[i]);
      else m.rheology.stress_rate<false>(Ls, state.S[i], state.dS[i]);
      // no shear strength left (fully damaged, or melted: von Mises Y = 0): S stays 0, and its
      // Hooke rate, undone by the yield limit every step, must not throttle the time step
      const bool fluid = state.D[i] >= 1.0 ||
          (m.rheology.kind == RheologyKind::VONMISES && m.rheology.yield(state.e[i], state.D[i]) <= 0.0);
      if (fluid)
        for (int k = 0; k < 6; k++) state.dS[i][k] = 0.0;
      const double f = (m.rheology.kind == RheologyKind::ELASTIC) ? (1.0 - state.D[i]) : 1.0;
      const double *S = state.S[i];
      const double sde = S[XX] * Ls[0] + S[YY] * Ls[4] + S[ZZ] * Ls[8] +
          S[XY] * (Ls[1] + Ls[3]) + S[XZ] * (Ls[2] + Ls[6]) + S[YZ] * (Ls[5] + Ls[7]);
      de += f * sde / rho;
    } else if (strength) {
      for (int k = 0; k < 6; k++) state.dS[i][k] = 0.0;
    }
    state.de[i] = energy_compatible ? 0.0 : de;
    if (balsara) {
      const double cx = L[7] - L[5], cy = L[2] - L[6], cz = L[3] - L[1];
      const double curl = std::sqrt(cx * cx + cy * cy + cz * cz);
      bals[i] = std::fabs(divv) / (std::fabs(divv) + curl + 1e-4 * state.cs[i] / h[i]);
    }
  }
}

// Fracture (fracture.h): ds/dt with s = D^(1/3) from the largest principal value of the damaged
// total stress -p I + f S (p already reduced in tension, S already yield-limited) and the
// particle's flaws; dD/dt = 3 s^2 ds/dt is kept for output. Pointwise, after the gradients.
void PairRotSPHSolid::damage_rates()
{
  int flag, cols;
  const int *nflaws = atom->ivector[atom->find_custom("nflaws", flag, cols)];
  const double *emin = atom->dvector[atom->find_custom("eps_min", flag, cols)];
  const double *emax = atom->dvector[atom->find_custom("eps_max", flag, cols)];
  const int nlocal = atom->nlocal;
  const int *type = atom->type;
  // damage_h initial (OpenSPH, Damage.cpp): the growth rate c_g / (2h) uses h at flaw assignment
  const double *h = damage_h_initial ? atom->dvector[atom->find_custom("h_flaw", flag, cols)] : atom->radius;
  for (int i = 0; i < nlocal; i++) {
    const int t = type[i];
    const double s = state.D13[i];
    double ds = 0.0;
    if (frac_E[t] > 0.0 && nflaws[i] > 0 && s < 1.0) {
      const Material &m = mats[t];
      if (!(h[i] > 0.0))
        error->one(FLERR, "pair_style rotsph/solid: atom {} has flaws but no h at flaw assignment "
                          "(d_h_flaw = {}); damage_h initial needs it (fix rotsph/flaws sets it)",
                   atom->tag[i], h[i]);
      double sig[6] = {-state.p[i], -state.p[i], -state.p[i], 0.0, 0.0, 0.0};
      if (strength && m.rheology.has_strength()) {
        const double f = (m.rheology.kind == RheologyKind::ELASTIC) ? (1.0 - state.D[i]) : 1.0;
        for (int k = 0; k < 6; k++) sig[k] += f * state.S[i][k];
      }
      ds = fracture::damage_rate(sig, s, nflaws[i], emin[i], emax[i], frac_E[t], frac_cg[t], h[i]);
    }
    state.dD13[i] = ds;
    state.dD[i] = 3.0 * s * s * ds;
  }
}

// The pair loop. GRAD: the gradient sums (zero_gradient_sums). FORCES: accelerations from
// stress divergence, artificial viscosity and artificial stress, and (COMPAT) the pair forces
// for the compatible energy. The forces need no gradient, so one pass does both from the same
// distance and kernel gradient; only Balsara's switch (BALS) needs the gradient first, and then
// the loop runs twice, GRAD alone and FORCES alone, with the same sums in the same order.
// BODY: a pair that may not carry shear gets the pressure part of the force only.
template <int GRAD, int FORCES, int CORR, int STRENGTH, int AV, int BALS, int ASTR, int COMPAT, int BODY>
PYROTSPH_HOT void PairRotSPHSolid::loop_pairs()
{
  static_assert(!(GRAD && BALS), "Balsara's switch needs the gradient before the forces");
  static_assert(FORCES || !(STRENGTH || AV || BALS || ASTR || COMPAT), "force terms without forces");
  double **x = atom->x, **v = atom->v, **f = atom->f;
  const double *rmass = atom->rmass, *h = atom->radius, *rho = state.rho, *cs = state.cs;
  const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
  if (GRAD) zero_gradient_sums<CORR, BODY>(nall);
  if (FORCES && AV && !COMPAT) for (int i = 0; i < nall; i++) deav[i] = 0.0;
  const Pairs pl = pairs();
  const int inum = pl.inum;
  const int *ilist = pl.ilist, *numneigh = pl.numneigh;
  int *const *firstneigh = pl.firstneigh;
  // compatible energy: the pair forces of the pairs within reach, in list order (the skin pairs
  // are not: one bit each says which), for compatible_kick's pair work
  {
    size_t npairs = 0;
    int longest = 0;
    for (int ii = 0; ii < inum; ii++) {
      npairs += numneigh[ilist[ii]];
      longest = std::max(longest, numneigh[ilist[ii]]);
    }
    reach.fit(longest);
    if (COMPAT) {
      fpair_keep.assign((npairs + 63) / 64, 0);
      fpair_store.rewind();
    }
  }
  size_t ip = 0;
  const double alpha = av_alpha, beta = av_beta, eps_n = as_n;
  const double inv_wd = 1.0 / Kernel::value(1.0 / as_eta, 1.0);
  const bool as_n4 = (as_n == 4.0);
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const double xi = x[i][0], yi = x[i][1], zi = x[i][2];
    const double vxi = v[i][0], vyi = v[i][1], vzi = v[i][2];
    const double hi = h[i], mi = rmass[i], rhoi = rho[i], ci = cs[i];
    const double *qi = qstress[i];
    const double *ri = ASTR ? rstress[i] : nullptr;
    const int shi = BODY ? shear[i] : 0;
    const double pqi = BODY ? pq[i] : 0.0;
    double fxi = 0.0, fyi = 0.0, fzi = 0.0, dei = 0.0;
    // GRAD: i's gradient sums in registers (to xsum[i] at the end if i carries no shear)
    const double voli = GRAD ? vol[i] : 0.0;
    double gi[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0}, Mi[6] = {0, 0, 0, 0, 0, 0};
    const int *jlist = firstneigh[i];
    const int jnum = numneigh[i];
    // the entries within reach first, without a branch (the skin pairs, up to a tenth of the
    // entries, come in no pattern the predictor can learn), then the pair terms for those alone
    int nr = 0;
    int *rj = reach.j.data();
    double *rdx = reach.dx.data(), *rdy = reach.dy.data(), *rdz = reach.dz.data(),
           *rrsq = reach.rsq.data(), *rhs = reach.hsum.data();
    uint64_t keep = 0;    // this row's bits of the current word of fpair_keep
    for (int jj = 0; jj < jnum; jj++) {
      const int j = jlist[jj] & NEIGHMASK;
      const double dx = xi - x[j][0], dy = yi - x[j][1], dz = zi - x[j][2];
      const double rsq = dx * dx + dy * dy + dz * dz;
      const double hsum = hi + h[j];
      const bool in = !(rsq >= hsum * hsum);
      rj[nr] = j;
      rdx[nr] = dx;
      rdy[nr] = dy;
      rdz[nr] = dz;
      rrsq[nr] = rsq;
      rhs[nr] = hsum;
      nr += in;
      if (COMPAT) {
        const size_t e = ip + jj;
        keep |= uint64_t(in) << (e & 63);
        if ((e & 63) == 63 || jj == jnum - 1) {
          fpair_keep[e >> 6] |= keep;
          keep = 0;
        }
      }
    }
    ip += jnum;
    for (int k = 0; k < nr; k++) {
      const int j = rj[k];
      const double dx = rdx[k], dy = rdy[k], dz = rdz[k], rsq = rrsq[k], hsum = rhs[k];
      const double hij = 0.5 * hsum;
      const double r = std::sqrt(rsq);
      const double dvx = vxi - v[j][0], dvy = vyi - v[j][1], dvz = vzi - v[j][2];
      // F = num_k / D_k. With the viscosity, Pi = (-alpha cbar mu + beta mu^2) / rhobar with
      // mu = h vr / A, as num_pi / D_pi, and the two share one division, 1 / (D_k D_pi); Pi has
      // no branch: in fragmenting material neighbours approach and recede at random, and that
      // branch cost a fifth of the pair loop's time in the breaking chunks of the 10k default
      // impact. A receding pair has vr clamped to 0 and so Pi = 0 exactly. (With Balsara's
      // switch the gradient pass takes F = num_k / D_k: the two passes' F agree to round-off.)
      double num_k, D_k, F, pi_ij = 0.0;
      if constexpr (FORCES && AV) {
        Kernel::grad_over_r_parts(r, hij, num_k, D_k);
        const double vr = std::min(dvx * dx + dvy * dy + dvz * dz, 0.0);
        const double A = rsq + 0.01 * (hij * hij), hvr = hij * vr;
        const double D_pi = A * A * (0.5 * (rhoi + rho[j]));
        const double inv = 1.0 / (D_k * D_pi);
        F = num_k * (D_pi * inv);
        pi_ij = hvr * (beta * hvr - alpha * 0.5 * (ci + cs[j]) * A) * (D_k * inv);
        if (BALS) pi_ij *= 0.5 * (bals[i] + bals[j]);
      } else {
        Kernel::grad_over_r_parts(r, hij, num_k, D_k);
        F = num_k / D_k;
      }
      const double gx = F * dx, gy = F * dy, gz = F * dz;
      if (GRAD) {
        // t = (v_i - v_j) (x) grad_i W, s = F r r; G_i += V_j (v_j - v_i) (x) grad_i W,
        // G_j += V_i (v_i - v_j) (x) grad_j W (same sign); M_i += -V_j F r r (symmetric)
        const double volj = vol[j];
        double t[9], sr[6];
        t[0] = dvx * gx; t[1] = dvx * gy; t[2] = dvx * gz;
        t[3] = dvy * gx; t[4] = dvy * gy; t[5] = dvy * gz;
        t[6] = dvz * gx; t[7] = dvz * gy; t[8] = dvz * gz;
        if (CORR) {
          sr[0] = F * dx * dx; sr[1] = F * dy * dy; sr[2] = F * dz * dz;
          sr[3] = F * dx * dy; sr[4] = F * dx * dz; sr[5] = F * dy * dz;
        }
        if (BODY && shi >= 0 && shear[j] != shi) {
          // a left-out pair of a shear particle (another body, or j without shear): rare, in memory
          double *xi15 = xsum_row(i, nlocal), *xj = xsum_row(j, nlocal);
          for (int k = 0; k < 9; k++) {
            xi15[k] -= volj * t[k];
            xj[k] -= voli * t[k];
          }
          if (CORR)
            for (int k = 0; k < 6; k++) {
              xi15[9 + k] -= volj * sr[k];
              xj[9 + k] -= voli * sr[k];
            }
        } else {
          // a shear pair, or (i carries no shear) a left-out one whose i part stays in gi
          double *gj = (BODY && shi < 0) ? xsum_row(j, nlocal) : gsum[j];
          double *mj = (BODY && shi < 0) ? xsum_row(j, nlocal) + 9 : (CORR ? msum_row(j, nlocal) : nullptr);
          for (int k = 0; k < 9; k++) {
            gi[k] -= volj * t[k];
            gj[k] -= voli * t[k];
          }
          if (CORR)
            for (int k = 0; k < 6; k++) {
              Mi[k] -= volj * sr[k];
              mj[k] -= voli * sr[k];
            }
        }
      }
      if constexpr (!FORCES) continue;
      const double *qj = qstress[j];
      double T[6];
      if (BODY && (shi < 0 || shear[j] != shi)) {
        T[XX] = T[YY] = T[ZZ] = pqi + pq[j];
        T[XY] = T[XZ] = T[YZ] = 0.0;
      } else if (STRENGTH) {
        for (int k = 0; k < 6; k++) T[k] = qi[k] + qj[k];
      } else {
        T[XX] = T[YY] = T[ZZ] = qi[XX] + qj[XX];
        T[XY] = T[XZ] = T[YZ] = 0.0;
      }
      if (ASTR) {
        // (W(r)/W(dp))^n with dp = h/eta: the normalisation cancels, so W(dp) is a constant
        const double w = Kernel::value(r, hij) * hij * hij * hij * inv_wd;
        const double w2 = w * w;
        const double fr = as_n4 ? w2 * w2 : std::pow(w, eps_n);
        const double *rj = rstress[j];
        for (int k = 0; k < 6; k++) T[k] += fr * (ri[k] + rj[k]);
      }
      // (T - Pi I) . grad_i W
      const double ax = (T[XX] - pi_ij) * gx + T[XY] * gy + T[XZ] * gz;
      const double ay = T[XY] * gx + (T[YY] - pi_ij) * gy + T[YZ] * gz;
      const double az = T[XZ] * gx + T[YZ] * gy + (T[ZZ] - pi_ij) * gz;
      const double mj = rmass[j];
      const double mimj = mi * mj;
      if (COMPAT) {
        // the pair force rounded to single precision, stored for the kick's work and applied to
        // both momenta as stored, so that the work is exactly that of the applied forces
        float *fp = fpair_store.push();
        const double fpx = PyroSPH::store_rounded(mimj * ax, fp), fpy = PyroSPH::store_rounded(mimj * ay, fp + 1),
                     fpz = PyroSPH::store_rounded(mimj * az, fp + 2);
        fxi += fpx;
        fyi += fpy;
        fzi += fpz;
        f[j][0] -= fpx;
        f[j][1] -= fpy;
        f[j][2] -= fpz;
        continue;
      }
      fxi += mj * ax;
      fyi += mj * ay;
      fzi += mj * az;
      f[j][0] -= mimj * ax;
      f[j][1] -= mimj * ay;
      f[j][2] -= mimj * az;
      if (AV && pi_ij != 0.0) {
        const double w = 0.5 * pi_ij * (dvx * gx + dvy * gy + dvz * gz);
        dei += mj * w;
        deav[j] += mi * w;
      }
    }
    if (FORCES) {
      // (with COMPAT the sums are of the stored pair forces already)
      const double s = COMPAT ? 1.0 : mi;
      f[i][0] += s * fxi;
      f[i][1] += s * fyi;
      f[i][2] += s * fzi;
    }
    if (FORCES && AV && !COMPAT) deav[i] += dei;
    if (GRAD) {
      double *gsi = (BODY && shi < 0) ? xsum_row(i, nlocal) : gsum[i];
      double *msi = (BODY && shi < 0) ? xsum_row(i, nlocal) + 9 : (CORR ? msum_row(i, nlocal) : nullptr);
      for (int k = 0; k < 9; k++) gsi[k] += gi[k];
      if (CORR) for (int k = 0; k < 6; k++) msi[k] += Mi[k];
    }
  }
}

/* ---------------------------------------------------------------------- */

void PairRotSPHSolid::compute(int eflag, int vflag)
{
  ev_init(eflag, vflag);
  state.refresh(lmp);
  grow_scratch();
  // a run's set-up evaluates the forces anew (the state may have been changed in between)
  if (update->setupflag) kick_ready = false;
  const int nlocal = atom->nlocal;
  const int *type = atom->type;

  // Plasticity: limit the deviatoric stress before it is used and sent to ghosts.
  if (strength)
    for (int i = 0; i < nlocal; i++)
      mats[type[i]].rheology.plastic_limit(state.S[i], state.e[i], state.D[i]);

  comm_mode = COMM_STATE;
  comm->forward_comm(this);
  const int nall = nlocal + atom->nghost;
  // the own pair list, at every LAMMPS rebuild (atoms exchanged, ghosts new: ago 0), from the
  // positions and h of that build, as the integrator's rebuild test assumes
  if (own_list && (neighbor->ago == 0 || plist.nall() != nall))
    plist.build(nlocal, nall, atom->x, atom->radius, neighbor->skin);
  pointwise(nall);

  const bool body = shear_body && strength;
  const int idx = (strength ? 1 : 0) | (av ? 2 : 0) | (balsara ? 4 : 0) | (astress ? 8 : 0) |
      (energy_compatible ? 16 : 0) | (body ? 32 : 0);
  if (balsara) {
    // the switch needs div v and curl v of every neighbour before the forces: two passes
    if (correction) {
      if (body) loop_pairs<1, 0, 1, 0, 0, 0, 0, 0, 1>();
      else loop_pairs<1, 0, 1, 0, 0, 0, 0, 0, 0>();
    } else {
      if (body) loop_pairs<1, 0, 0, 0, 0, 0, 0, 0, 1>();
      else loop_pairs<1, 0, 0, 0, 0, 0, 0, 0, 0>();
    }
    finish_gradient();
    comm_mode = COMM_BALSARA;
    comm->forward_comm(this);
    (this->*pair_table[idx])();
  } else {
    (this->*pair_table[idx | 64 | (correction ? 128 : 0)])();    // gradient and forces in one pass
    finish_gradient();
  }
  if (fracture_active) damage_rates();
  // AV heating after finish_gradient, which sets de (the same sums in the same order either way)
  if (av && !energy_compatible)
    for (int i = 0; i < nlocal; i++) state.de[i] += deav[i];
}

template <class OnPair, class OnDone>
__attribute__((always_inline)) inline void PairRotSPHSolid::for_each_force_pair(OnPair &&pair, OnDone &&done)
{
  const Pairs pl = pairs();
  const int *ilist = pl.ilist, *numneigh = pl.numneigh;
  int *const *firstneigh = pl.firstneigh;
  size_t ip = 0;
  PyroSPH::PairForces::Reader forces(fpair_store);
  for (int ii = 0; ii < pl.inum; ii++) {
    const int i = ilist[ii];
    const int *jlist = firstneigh[i];
    for (int jj = 0; jj < numneigh[i]; jj++, ip++) {
      if (!kept(ip)) continue;    // out of reach at the force evaluation: no work
      pair(i, jlist[jj] & NEIGHMASK, forces.next());
    }
    done(i);
  }
}

// Compatibly-differenced energy (Owen 2014): each pair's work F_ij . (vbar_i - vbar_j) dtk is
// split equally between i and j, so kinetic + internal energy is conserved to round-off.
PYROTSPH_HOT void PairRotSPHSolid::compatible_kick(double dtk, double **vold)
{
  if (!energy_compatible) return;
  state.refresh(lmp);
  const int nlocal = atom->nlocal;
  const double *rmass = atom->rmass;
  double **v = atom->v, **kick = kick_rows();
  if (kick_ready) {
    // The first kick of a step, from v^{n+1} (= vold) with the forces of the last final kick:
    // its time-centred velocity is v^{n+1} + (dtk / (2 kick_dtk)) delta, so its work is a sum of
    // the final kick's A and B, if v^{n+1} is still what that kick left (no fix changed it).
    kick_ready = false;
    int same = nlocal == kick_nlocal;
    for (int i = 0; i < nlocal && same; i++)
      same = vold[i][0] == kick[i][0] && vold[i][1] == kick[i][1] && vold[i][2] == kick[i][2];
    int all;
    MPI_Allreduce(&same, &all, 1, MPI_INT, MPI_MIN, world);
    if (all) {
      const double r = dtk / (2.0 * kick_dtk);
      for (int i = 0; i < nlocal; i++)
        state.e[i] -= 0.5 * dtk * (kick[i][6] + r * kick[i][7]) / rmass[i];
      return;
    }
  }
  for (int i = 0; i < nlocal; i++)
    for (int k = 0; k < 3; k++) kick[i][k] = 0.5 * (v[i][k] + vold[i][k]);
  comm_mode = COMM_VBAR;
  comm->forward_comm(this);
  double dui = 0.0;
  for_each_force_pair(
      [&](int i, int j, const float *fp) {
        const double *vi = kick[i], *vj = kick[j];
        const double w = 0.5 * dtk * (fp[0] * (vi[0] - vj[0]) + fp[1] * (vi[1] - vj[1]) + fp[2] * (vi[2] - vj[2]));
        dui -= w;
        if (j < nlocal) state.e[j] -= w / rmass[j];
      },
      [&](int i) {
        state.e[i] += dui / rmass[i];
        dui = 0.0;
      });
}

// The kick after the force evaluation, from vold = v^{n+1/2} to v = v^{n+1}: its time-centred
// velocity is v - delta / 2 with delta = v - vold, and its work on particle i is
// -dtk / 2 (A_i - B_i / 2), with A_i = sum_j fp.(v_i - v_j) and B_i = sum_j fp.(delta_i - delta_j)
// over i's pairs (each pair's work shared by its two particles, as in compatible_kick).
PYROTSPH_HOT void PairRotSPHSolid::compatible_kick_final(double dtk, double **vold)
{
  if (!energy_compatible) return;
  state.refresh(lmp);
  const int nlocal = atom->nlocal;
  const double *rmass = atom->rmass;
  double **v = atom->v, **kick = kick_rows();
  for (int i = 0; i < nlocal; i++) {
    for (int k = 0; k < 3; k++) {
      kick[i][k] = v[i][k];
      kick[i][3 + k] = v[i][k] - vold[i][k];
    }
    kick[i][6] = kick[i][7] = 0.0;
  }
  comm_mode = COMM_KICK;
  comm->forward_comm(this);
  double ai = 0.0, bi = 0.0;
  for_each_force_pair(
      [&](int i, int j, const float *fp) {
        const double *ki = kick[i];
        double *kj = kick[j];
        const double a = fp[0] * (ki[0] - kj[0]) + fp[1] * (ki[1] - kj[1]) + fp[2] * (ki[2] - kj[2]);
        const double b = fp[0] * (ki[3] - kj[3]) + fp[1] * (ki[4] - kj[4]) + fp[2] * (ki[5] - kj[5]);
        ai += a;
        bi += b;
        if (j < nlocal) {
          kj[6] += a;
          kj[7] += b;
        }
      },
      [&](int i) {
        kick[i][6] += ai;
        kick[i][7] += bi;
        ai = bi = 0.0;
      });
  for (int i = 0; i < nlocal; i++) state.e[i] -= 0.5 * dtk * (kick[i][6] - 0.5 * kick[i][7]) / rmass[i];
  kick_ready = true;
  kick_nlocal = nlocal;
  kick_dtk = dtk;
}

int PairRotSPHSolid::pack_forward_comm(int n, int *list_, double *buf, int, int *)
{
  int m = 0;
  if (comm_mode == COMM_STATE) {
    double **v = atom->v;
    for (int k = 0; k < n; k++) {
      const int j = list_[k];
      buf[m++] = v[j][0];
      buf[m++] = v[j][1];
      buf[m++] = v[j][2];
      buf[m++] = state.rho[j];
      buf[m++] = state.e[j];
      buf[m++] = state.D[j];
      buf[m++] = atom->radius[j];
      if (strength)
        for (int c = 0; c < 6; c++) buf[m++] = state.S[j][c];
    }
  } else if (comm_mode == COMM_BALSARA) {
    for (int k = 0; k < n; k++) buf[m++] = bals[list_[k]];
  } else {
    const int w = comm_mode == COMM_KICK ? 6 : 3;
    double **kick = kick_rows();
    for (int k = 0; k < n; k++)
      for (int c = 0; c < w; c++) buf[m++] = kick[list_[k]][c];
  }
  return m;
}

void PairRotSPHSolid::unpack_forward_comm(int n, int first, double *buf)
{
  int m = 0;
  const int last = first + n;
  if (comm_mode == COMM_STATE) {
    double **v = atom->v;
    for (int j = first; j < last; j++) {
      v[j][0] = buf[m++];
      v[j][1] = buf[m++];
      v[j][2] = buf[m++];
      state.rho[j] = buf[m++];
      state.e[j] = buf[m++];
      state.D[j] = buf[m++];
      atom->radius[j] = buf[m++];
      if (strength)
        for (int c = 0; c < 6; c++) state.S[j][c] = buf[m++];
    }
  } else if (comm_mode == COMM_BALSARA) {
    for (int j = first; j < last; j++) bals[j] = buf[m++];
  } else {
    const int w = comm_mode == COMM_KICK ? 6 : 3;
    double **kick = kick_rows();
    for (int j = first; j < last; j++)
      for (int c = 0; c < w; c++) kick[j][c] = buf[m++];
  }
}

double PairRotSPHSolid::memory_usage()
{
  const int t = nmax_terms;
  const int per_atom = 1 + 6 + 9 + ((t & 1) ? 1 : 0) + ((t & 2) ? 6 : 0) + ((t & 4) ? 6 : 0) +
      ((t & 8) ? 1 : 0) + ((t & 32) ? 16 : 0);
  return (double) nmax * per_atom * sizeof(double) + ((t & 32) ? nmax * sizeof(int) : 0) +
      fpair_store.bytes() + fpair_keep.capacity() * sizeof(uint64_t) + (own_list ? plist.bytes() : 0.0);
}
