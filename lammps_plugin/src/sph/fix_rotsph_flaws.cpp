// pyrotsph: fix rotsph/flaws (see docs/fix_rotsph_flaws.md).
#include "fix_rotsph_flaws.h"

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "force.h"
#include "group.h"
#include "modify.h"
#include "pair_rotsph_solid.h"
#include "utils.h"

#include "fracture.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <vector>

using namespace LAMMPS_NS;
using namespace PyroSPH;

// d_h_flaw: h at flaw assignment [m] (the damage growth rate c_g / (2h) of damage_h initial)
static const char *flaws_fix_args = "ROTSPH_FLAWS all property/atom i_nflaws d_eps_min d_eps_max d_h_flaw";

FixRotSPHFlaws::FixRotSPHFlaws(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  vector_flag = 1;
  size_vector = 8;
  global_freq = 1;
  extvector = 0;
  if (!atom->rmass_flag)
    error->all(FLERR, "fix rotsph/flaws needs per-atom masses (atom_style sphere): the body volume is "
                      "the sum of m / rho");
  if (!atom->tag_enable) error->all(FLERR, "fix rotsph/flaws needs atom IDs (flaws follow the ID order)");
  bool have_seed = false;
  for (int i = 3; i < narg; i++) {
    const std::string k = arg[i];
    if (k == "seed") {
      if (i + 1 >= narg) error->all(FLERR, "fix rotsph/flaws: keyword 'seed' is missing its value");
      const bigint s = utils::bnumeric(FLERR, arg[++i], false, lmp);
      if (s <= 0) error->all(FLERR, "fix rotsph/flaws: seed must be a positive integer, got {}", s);
      seed = (uint64_t) s;
      have_seed = true;
    } else if (k == "volume") {
      if (i + 1 >= narg) error->all(FLERR, "fix rotsph/flaws: keyword 'volume' is missing its value");
      volume_set = utils::numeric(FLERR, arg[++i], false, lmp);
      if (!(volume_set > 0.0) || !std::isfinite(volume_set))
        error->all(FLERR, "fix rotsph/flaws: volume must be positive [m^3], got {}", volume_set);
    } else
      error->all(FLERR, "fix rotsph/flaws: unknown keyword '{}' (seed, volume)", k);
  }
  if (!have_seed)
    error->all(FLERR, "fix rotsph/flaws: missing 'seed S' (a positive integer; the same seed gives the "
                      "same flaws on any number of ranks)");
}

// The per-atom arrays are a fix property/atom (migrate with atoms, dumpable, readable from Python).
void FixRotSPHFlaws::post_constructor()
{
  int flag, cols;
  const int a = atom->find_custom("nflaws", flag, cols);
  if (a < 0) {
    modify->add_fix(flaws_fix_args);
    return;
  }
  if (flag != 0 || cols != 0)
    error->all(FLERR, "fix rotsph/flaws: per-atom 'nflaws' exists but is not an integer vector");
  for (const char *name : {"eps_min", "eps_max", "h_flaw"}) {
    const int b = atom->find_custom(name, flag, cols);
    if (b < 0 || flag != 1 || cols != 0)
      error->all(FLERR, "fix rotsph/flaws: per-atom 'nflaws' exists but '{}' is missing or not a double vector", name);
  }
}

int FixRotSPHFlaws::setmask() { return 0; }

// Once: the first run (or run 0) after the fix is defined draws the flaws. Later inits keep them.
void FixRotSPHFlaws::init()
{
  if (!assigned) {
    assign();
    assigned = true;
  }
}

// Measure the body, gather the IDs on rank 0 (in rank order), draw there in ID order, scatter
// back into the per-atom arrays.
void FixRotSPHFlaws::assign()
{
  auto *pair = dynamic_cast<PairRotSPHSolid *>(force->pair);
  if (!pair) error->all(FLERR, "fix rotsph/flaws needs pair_style rotsph/solid (the Weibull k and m are pair_coeff material constants)");
  pair->state.refresh(lmp);
  Body b;
  measure(*pair, b);
  const int np = comm->nprocs;
  std::vector<int> counts(np), displs(np);
  const std::vector<tagint> alltags = gather_tags(b, counts, displs);
  const double t0 = MPI_Wtime();
  double stats[5] = {0, 0, 0, 0, 0};    // total, weakest, strongest, duplicate tag, time
  const std::vector<double> result = draw(b, alltags, stats, t0);
  MPI_Bcast(stats, 5, MPI_DOUBLE, 0, world);
  if (stats[3] != 0.0)
    error->all(FLERR, "fix rotsph/flaws: atom ID {} appears twice in group {}", (bigint) stats[3], group->names[igroup]);
  scatter(b, result, counts, displs);
  const double secs = MPI_Wtime() - t0;
  report(b, stats, secs);
}

// The group's atoms, their volume and Weibull constants (one body: one k, one m), checked.
void FixRotSPHFlaws::measure(const PairRotSPHSolid &pair, Body &b)
{
  const double *rho = pair.state.rho;
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask, *type = atom->type;
  const double *rmass = atom->rmass;
  double vol = 0.0;
  double kmin = HUGE_VAL, kmax = -HUGE_VAL, mmin = HUGE_VAL, mmax = -HUGE_VAL;
  int bad_type = 0, bad_mass = 0;
  tagint bad_tag = 0;
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const Material &mat = pair.material(type[i]);
    if (!mat.fracture.enabled || !(mat.young_modulus() > 0.0)) bad_type = type[i];
    if (!(rmass[i] > 0.0)) {
      bad_mass = 1;
      bad_tag = atom->tag[i];
    }
    const double r = rho[i] > 0.0 ? rho[i] : mat.rho0;
    vol += rmass[i] / r;
    kmin = std::min(kmin, mat.fracture.weibull_k);
    kmax = std::max(kmax, mat.fracture.weibull_k);
    mmin = std::min(mmin, mat.fracture.weibull_m);
    mmax = std::max(mmax, mat.fracture.weibull_m);
    b.tags.push_back(atom->tag[i]);
    b.local.push_back(i);
  }
  int ibuf[2] = {bad_type, bad_mass}, iall[2];
  MPI_Allreduce(ibuf, iall, 2, MPI_INT, MPI_MAX, world);
  if (iall[0])
    error->all(FLERR, "fix rotsph/flaws: atom type {} in group {} has a material without fracture "
                      "(flaws need 'fracture weibull' and a Young's modulus, i.e. shear > 0)",
               iall[0], group->names[igroup]);
  if (iall[1])
    error->all(FLERR, "fix rotsph/flaws: every atom of group {} needs a mass > 0 (atom {} on some rank has none)",
               group->names[igroup], bad_tag);
  double dmin[2] = {kmin, mmin}, dmax[2] = {kmax, mmax}, amin[2], amax[2], vall;
  MPI_Allreduce(dmin, amin, 2, MPI_DOUBLE, MPI_MIN, world);
  MPI_Allreduce(dmax, amax, 2, MPI_DOUBLE, MPI_MAX, world);
  MPI_Allreduce(&vol, &vall, 1, MPI_DOUBLE, MPI_SUM, world);
  bigint nb = (int) b.tags.size(), ntot;
  MPI_Allreduce(&nb, &ntot, 1, MPI_LMP_BIGINT, MPI_SUM, world);
  if (ntot == 0) error->all(FLERR, "fix rotsph/flaws: group {} has no atoms", group->names[igroup]);
  // (3 values per atom are scattered with int counts)
  if (ntot > (bigint) 700000000) error->all(FLERR, "fix rotsph/flaws: at most 7e8 atoms per body, group has {}", ntot);
  if (amin[0] != amax[0] || amin[1] != amax[1])
    error->all(FLERR, "fix rotsph/flaws: the atoms of group {} have different Weibull constants "
                      "(k {} to {}, m {} to {}); one body needs one material (one fix per body)",
               group->names[igroup], amin[0], amax[0], amin[1], amax[1]);
  b.ntot = ntot;
  b.k = amin[0];
  b.m = amin[1];
  b.V = volume_set > 0.0 ? volume_set : vall;
  if (!(b.V > 0.0) || !std::isfinite(b.V))
    error->all(FLERR, "fix rotsph/flaws: body volume of group {} is {} (needs masses and densities > 0)",
               group->names[igroup], b.V);
}

// The IDs of the body's atoms on rank 0, in rank order; counts and displs: each rank's share.
std::vector<tagint> FixRotSPHFlaws::gather_tags(const Body &b, std::vector<int> &counts, std::vector<int> &displs)
{
  const int me = comm->me, np = comm->nprocs, nmine = (int) b.tags.size();
  MPI_Gather(&nmine, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, world);
  std::vector<tagint> alltags;
  if (me == 0) {
    alltags.resize((int) b.ntot);
    for (int r = 0, off = 0; r < np; r++) {
      displs[r] = off;
      off += counts[r];
    }
  }
  MPI_Gatherv(b.tags.data(), nmine, MPI_LMP_TAGINT, alltags.data(), counts.data(), displs.data(),
              MPI_LMP_TAGINT, 0, world);
  return alltags;
}

// Rank 0: the flaws of the gathered atoms, drawn in the order of their IDs; per atom (in the
// gathered order) the number of flaws and the activation strains of the first and the last.
// stats: total, weakest, strongest, a duplicate ID (0: none), time since t0.
std::vector<double> FixRotSPHFlaws::draw(const Body &b, const std::vector<tagint> &alltags, double *stats,
                                         double t0) const
{
  std::vector<double> result;
  if (comm->me != 0) return result;
  const int n = (int) b.ntot;
  const double m = b.m;
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int p, int q) { return alltags[p] < alltags[q]; });
  for (int q = 1; q < n; q++)
    if (alltags[order[q]] == alltags[order[q - 1]]) stats[3] = (double) alltags[order[q]];
  std::vector<uint32_t> cnt(n);
  std::vector<uint64_t> first(n), last(n);
  const uint64_t total = fracture::draw_flaws((uint64_t) n, seed, cnt.data(), first.data(), last.data());
  const double weakest = fracture::weakest_strain(b.k, m, b.V);
  result.resize(3 * (size_t) n);
  for (int q = 0; q < n; q++) {
    double *r = &result[3 * (size_t) order[q]];
    r[0] = (double) cnt[q];
    r[1] = fracture::activation_strain(first[q], weakest, m);
    r[2] = fracture::activation_strain(last[q], weakest, m);
  }
  stats[0] = (double) total;
  stats[1] = weakest;
  stats[2] = fracture::activation_strain(total, weakest, m);
  stats[4] = MPI_Wtime() - t0;
  return result;
}

// Each rank's share of the drawn flaws into its atoms' arrays (h_flaw: h now).
void FixRotSPHFlaws::scatter(const Body &b, const std::vector<double> &result, const std::vector<int> &counts,
                             const std::vector<int> &displs)
{
  int flag, cols;
  int *nflaws = atom->ivector[atom->find_custom("nflaws", flag, cols)];
  double *eps_min = atom->dvector[atom->find_custom("eps_min", flag, cols)];
  double *eps_max = atom->dvector[atom->find_custom("eps_max", flag, cols)];
  double *h_flaw = atom->dvector[atom->find_custom("h_flaw", flag, cols)];
  const int np = comm->nprocs, nmine = (int) b.local.size();
  std::vector<double> mine(3 * (size_t) nmine);
  std::vector<int> c3(np), d3(np);
  for (int r = 0; r < np; r++) {
    c3[r] = 3 * counts[r];
    d3[r] = 3 * displs[r];
  }
  MPI_Scatterv(result.data(), c3.data(), d3.data(), MPI_DOUBLE, mine.data(), 3 * nmine, MPI_DOUBLE, 0, world);
  for (int q = 0; q < nmine; q++) {
    const int i = b.local[q];
    nflaws[i] = (int) mine[3 * q];
    eps_min[i] = mine[3 * q + 1];
    eps_max[i] = mine[3 * q + 2];
    h_flaw[i] = atom->radius[i];
  }
}

// The fix's output vector, and the log line.
void FixRotSPHFlaws::report(const Body &b, const double *stats, double secs)
{
  const bigint ntot = b.ntot;
  const double V = b.V, k = b.k, m = b.m;
  info[0] = stats[0];
  info[1] = (double) ntot;
  info[2] = V;
  info[3] = stats[1];
  info[4] = stats[2];
  info[5] = k;
  info[6] = m;
  info[7] = secs;
  if (comm->me == 0)
    utils::logmesg(lmp,
                   "rotsph/flaws ({}): {} particles, {} flaws (N ln N = {:.0f}), V = {:.6g} m^3, "
                   "k = {:.4g} 1/m^3, m = {:g}, eps from {:.6g} to {:.6g}, {:.3f} s\n",
                   group->names[igroup], ntot, (bigint) stats[0], (double) ntot * std::log((double) ntot), V,
                   k, m, stats[1], stats[2], secs);
}

// 1 flaws, 2 particles, 3 volume, 4 weakest strain, 5 strongest strain, 6 k, 7 m, 8 draw time [s]
double FixRotSPHFlaws::compute_vector(int n) { return (n >= 0 && n < 8) ? info[n] : 0.0; }
