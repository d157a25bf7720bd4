// pyrotsph: fix rotsph/integrate (see docs/fix_rotsph_integrate.md).
#include "fix_rotsph_integrate.h"

#include "pages.h"

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "force.h"
#include "group.h"
#include "modify.h"
#include "neighbor.h"
#include "output.h"
#include "pair.h"
#include "pair_rotsph_solid.h"
#include "reneighbor.h"
#include "domain.h"
#include "timer.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <cstring>
#include <limits>

using namespace LAMMPS_NS;
using namespace FixConst;

static constexpr double BIG = std::numeric_limits<double>::max();

// Storage of the integrator's per-atom arrays: the previous derivatives (predictor-corrector),
// the velocity before a kick (compatible energy) and positions/h at the last neighbour build;
// the previous acceleration only for scheme pc (leapfrog does without it).
static const char *integ_fix_args =
    "ROTSPH_INTEG all property/atom d_pc_drho d_pc_de d2_pc_dS 6 d_pc_dD d_pc_dh "
    "d2_pc_v0 3 d2_pc_xhold 3 d_pc_hhold";
static const char *integ_pc_fix_args = "ROTSPH_INTEG_PC all property/atom d2_pc_a 3";

FixRotSPHIntegrate::FixRotSPHIntegrate(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  time_integrate = 1;
  force_reneighbor = 1;
  next_reneighbor = -1;
  scalar_flag = 1;
  vector_flag = 1;
  size_vector = 12;
  comm_forward = PyroSPH::RENEIGH_RECORD;
  extscalar = 0;
  extvector = 0;
  global_freq = 1;
  auto num = [&](int &i, const char *key) {
    if (i + 1 >= narg) error->all(FLERR, "fix rotsph/integrate: keyword '{}' is missing its value", key);
    return utils::numeric(FLERR, arg[++i], false, lmp);
  };
  auto positive = [&](const char *key, double v) {
    if (!(v > 0.0)) error->all(FLERR, "fix rotsph/integrate: '{}' must be > 0, got {}", key, v);
  };
  for (int i = 3; i < narg; i++) {
    const std::string k = arg[i];
    if (k == "scheme") {
      if (i + 1 >= narg) error->all(FLERR, "fix rotsph/integrate: keyword 'scheme' is missing its value");
      const std::string v = arg[++i];
      if (v == "pc") scheme = PC;
      else if (v == "leapfrog") scheme = LEAPFROG;
      else error->all(FLERR, "fix rotsph/integrate: unknown scheme '{}' (pc, leapfrog)", v);
    } else if (k == "courant") {
      courant = num(i, "courant");
      positive("courant", courant);
    } else if (k == "cd") {
      cd = num(i, "cd");
      if (cd < 0.0) error->all(FLERR, "fix rotsph/integrate: 'cd' must be >= 0 (0 = off), got {}", cd);
    } else if (k == "accel") {
      if (i + 1 < narg && strcmp(arg[i + 1], "off") == 0) {
        caccel = 0.0;
        i++;
      } else {
        caccel = num(i, "accel");
        positive("accel", caccel);
      }
    } else if (k == "cd_group") {
      if (i + 1 >= narg) error->all(FLERR, "fix rotsph/integrate: keyword 'cd_group' is missing its value");
      const int g = group->find(arg[++i]);
      if (g < 0) error->all(FLERR, "fix rotsph/integrate: cd_group '{}' is not a defined group", arg[i]);
      cd_groupbit = group->bitmask[g];
      cd_group_set = true;
    } else if (k == "cd_stress") {
      if (i + 1 >= narg) error->all(FLERR, "fix rotsph/integrate: keyword 'cd_stress' is missing its value");
      const std::string v = arg[++i];
      if (v == "full") cd_stress_reduced = false;
      else if (v == "reduced") cd_stress_reduced = true;
      else error->all(FLERR, "fix rotsph/integrate: unknown cd_stress '{}' (full, reduced)", v);
    } else if (k == "scale") {
      if (i + 2 >= narg) error->all(FLERR, "fix rotsph/integrate: 'scale' needs a quantity (rho, e, S, D) and a value");
      const std::string q = arg[++i];
      const double v = num(i, "scale");
      positive("scale", v);
      if (q == "rho") s_rho = v;
      else if (q == "e") s_e = v;
      else if (q == "S") s_S = v;
      else if (q == "D") s_D = v;
      else error->all(FLERR, "fix rotsph/integrate: unknown scale quantity '{}' (rho, e, S, D)", q);
    } else if (k == "divergence") {
      cdiv = num(i, "divergence");
      if (cdiv < 0.0) error->all(FLERR, "fix rotsph/integrate: 'divergence' must be >= 0 (0 = off), got {}", cdiv);
    } else if (k == "dtmax") {
      dtmax = num(i, "dtmax");
      positive("dtmax", dtmax);
    } else if (k == "dtmin") {
      dtmin = num(i, "dtmin");
      positive("dtmin", dtmin);
    } else if (k == "reneighbor") {
      if (i + 1 >= narg) error->all(FLERR, "fix rotsph/integrate: keyword 'reneighbor' is missing its value");
      const std::string v = arg[++i];
      if (v == "relative") reneigh_relative = true;
      else if (v == "absolute") reneigh_relative = false;
      else error->all(FLERR, "fix rotsph/integrate: unknown reneighbor '{}' (relative, absolute)", v);
    } else if (k == "hstop") {
      hstop_at = num(i, "hstop");
      if (!(hstop_at >= 0.0 && hstop_at <= 1.0))
        error->all(FLERR, "fix rotsph/integrate: 'hstop' must be in [0, 1] (0 = off), got {}", hstop_at);
    } else if (k == "adapt") {
      if (i + 1 >= narg) error->all(FLERR, "fix rotsph/integrate: keyword 'adapt' is missing its value");
      adapt = utils::logical(FLERR, arg[++i], false, lmp) == 1;
    } else
      error->all(FLERR, "fix rotsph/integrate: unknown keyword '{}'", k);
  }
  if (dtmin > 0.0 && dtmax > 0.0 && dtmin > dtmax)
    error->all(FLERR, "fix rotsph/integrate: dtmin ({}) exceeds dtmax ({})", dtmin, dtmax);
}

// Fixes may not be created inside another fix's constructor: add the storage afterwards.
void FixRotSPHIntegrate::post_constructor()
{
  int flag, cols;
  if (atom->find_custom("pc_drho", flag, cols) < 0) modify->add_fix(integ_fix_args);
  if (scheme == PC && atom->find_custom("pc_a", flag, cols) < 0) modify->add_fix(integ_pc_fix_args);
}

int FixRotSPHIntegrate::setmask()
{
  return INITIAL_INTEGRATE | POST_INTEGRATE | FINAL_INTEGRATE | END_OF_STEP | POST_NEIGHBOR;
}

void FixRotSPHIntegrate::init()
{
  pair = dynamic_cast<PairRotSPHSolid *>(force->pair);
  if (!pair) error->all(FLERR, "fix rotsph/integrate needs pair_style rotsph/solid");
  if (pair->compatible_energy() && scheme != LEAPFROG)
    error->all(FLERR, "fix rotsph/integrate: the compatible energy scheme needs 'scheme leapfrog' "
                      "(its pairwise work uses the velocities of each kick)");
  if (!atom->rmass_flag) error->all(FLERR, "fix rotsph/integrate needs per-atom masses (atom_style sphere)");
  // Damage is integrated as s = D^(1/3) (fracture.h: dD/dt ~ D^(2/3) cannot start from D = 0).
  // A D set from outside since the last run (data file, set command) is taken over here.
  refresh();
  for (int i = 0; i < atom->nlocal; i++) {
    const double s = st.D13[i];
    if (std::fabs(s * s * s - st.D[i]) > 1e-12) st.D13[i] = std::cbrt(std::fmin(std::fmax(st.D[i], 0.0), 1.0));
  }
}

void FixRotSPHIntegrate::refresh() { st.refresh(lmp); }

namespace {
struct Extra {
  double **a, *drho, *de, **dS, *dD, *dh, **v0, **xhold, *hhold;
};
Extra extra(Atom *atom)
{
  int f, c;
  Extra x;
  const int ia = atom->find_custom("pc_a", f, c);
  x.a = ia >= 0 ? atom->darray[ia] : nullptr;    // (scheme pc only)
  x.drho = atom->dvector[atom->find_custom("pc_drho", f, c)];
  x.de = atom->dvector[atom->find_custom("pc_de", f, c)];
  x.dS = atom->darray[atom->find_custom("pc_dS", f, c)];
  x.dD = atom->dvector[atom->find_custom("pc_dD", f, c)];
  x.dh = atom->dvector[atom->find_custom("pc_dh", f, c)];
  x.v0 = atom->darray[atom->find_custom("pc_v0", f, c)];
  x.xhold = atom->darray[atom->find_custom("pc_xhold", f, c)];
  x.hhold = atom->dvector[atom->find_custom("pc_hhold", f, c)];
  return x;
}
}    // namespace

// Keep the state physical: 0 <= s = D^(1/3) <= 1 and D = s^3, h within (0, hcap], rho > 0.
void FixRotSPHIntegrate::clamp(int i)
{
  double &s = st.D13[i];
  if (s < 0.0) s = 0.0;
  else if (s > 1.0) s = 1.0;
  st.D[i] = s * s * s;
  double &h = atom->radius[i];
  const double cap = pair->h_cap();
  if (h > cap) {
    h = cap;
    nclamped++;
  }
  if (!std::isfinite(st.rho[i]) || !std::isfinite(st.e[i]) || !std::isfinite(h))
    error->one(FLERR, "fix rotsph/integrate: the state of atom {} is not finite (rho {}, e {}, h {})",
               atom->tag[i], st.rho[i], st.e[i], h);
  if (st.rho[i] <= 0.0)
    error->one(FLERR, "fix rotsph/integrate: density of atom {} became {} (time step too large?)",
               atom->tag[i], st.rho[i]);
}

void FixRotSPHIntegrate::setup(int)
{
  hstopped = false;    // a new hcap (pre yes); a run without set-up keeps its flag
  refresh();
  if (adapt) choose_dt();
}

void FixRotSPHIntegrate::setup_post_neighbor() { post_neighbor(); }

void FixRotSPHIntegrate::post_neighbor()
{
  Extra X = extra(atom);
  double **x = atom->x;
  for (int i = 0; i < atom->nlocal; i++) {
    for (int k = 0; k < 3; k++) X.xhold[i][k] = x[i][k];
    X.hhold[i] = atom->radius[i];
  }
  PyroSPH::release_free_slots(lmp);    // atoms moved: the pages of the free slots go back (state.h)
  const bool boxes = comm->nprocs > 1 && comm->style == Comm::BRICK && comm->mode == Comm::SINGLE &&
      !domain->triclinic;
  if (boxes) {
    const double mine[6] = {domain->sublo[0], domain->sublo[1], domain->sublo[2],
                            domain->subhi[0], domain->subhi[1], domain->subhi[2]};
    sub_boxes.resize(6 * static_cast<size_t>(comm->nprocs));
    MPI_Allgather(mine, 6, MPI_DOUBLE, sub_boxes.data(), 6, MPI_DOUBLE, world);
  } else {
    sub_boxes.clear();
  }
}

void FixRotSPHIntegrate::initial_integrate(int)
{
  refresh();
  Extra X = extra(atom);
  const double dt = update->dt;
  double **x = atom->x, **v = atom->v, **f = atom->f;
  const double *rmass = atom->rmass;
  const int *mask = atom->mask;
  const int nlocal = atom->nlocal;
  const bool strength = pair->strength_on();
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double im = 1.0 / rmass[i];
    for (int k = 0; k < 3; k++) {
      const double a = f[i][k] * im;
      X.v0[i][k] = v[i][k];
      if (scheme == PC) {
        X.a[i][k] = a;
        x[i][k] += v[i][k] * dt + 0.5 * a * dt * dt;
        v[i][k] += a * dt;
      } else {
        v[i][k] += 0.5 * a * dt;
      }
    }
    // first-order quantities: explicit predictor q + dt dq (trapezoidal corrector later)
    X.drho[i] = st.drho[i];
    X.de[i] = st.de[i];
    X.dD[i] = st.dD13[i];    // pc_dD holds the previous d(D^(1/3))/dt
    X.dh[i] = st.dh[i];
    st.rho[i] += dt * st.drho[i];
    st.e[i] += dt * st.de[i];
    st.D13[i] += dt * st.dD13[i];
    atom->radius[i] += dt * st.dh[i];
    if (strength)
      for (int k = 0; k < 6; k++) {
        X.dS[i][k] = st.dS[i][k];
        st.S[i][k] += dt * st.dS[i][k];
      }
  }
  if (scheme == LEAPFROG) {
    pair->compatible_kick(0.5 * dt, X.v0);    // no-op unless energy compatible
    for (int i = 0; i < nlocal; i++)
      if (mask[i] & groupbit)
        for (int k = 0; k < 3; k++) x[i][k] += dt * v[i][k];
  }
  for (int i = 0; i < nlocal; i++)
    if (mask[i] & groupbit) clamp(i);
}

// Force a rebuild when displacement plus h growth since the last build could let a pair into
// the kernel support unseen: a pair outside the list had r >= h_i + h_j + skin at the build, so
// it is safe while |d_i - d_j| + dh_i + dh_j stays below skin (0.9 skin: a margin for round-off).
// First the bound of every pair, 2 (max |d| + max(dh, 0)); where that fails and the box is not
// periodic, the bound per pair of neighbouring cells (reneighbor.h), with the ghosts' positions,
// displacements and h growth sent by their owners.
void FixRotSPHIntegrate::post_integrate()
{
  Extra X = extra(atom);
  double **x = atom->x;
  const double *h = atom->radius;
  const int nlocal = atom->nlocal;
  double dmax = 0.0, dhmax = 0.0, hmax = 0.0;
  // how far this rank's atoms are outside its sub-domain of the build, per axis and side (the
  // ghost test, reneighbor.h)
  double out[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  const double *mybox = sub_boxes.empty() ? nullptr : &sub_boxes[6 * static_cast<size_t>(comm->me)];
  for (int i = 0; i < nlocal; i++) {
    const double dx = x[i][0] - X.xhold[i][0], dy = x[i][1] - X.xhold[i][1],
                 dz = x[i][2] - X.xhold[i][2];
    dmax = std::fmax(dmax, dx * dx + dy * dy + dz * dz);
    dhmax = std::fmax(dhmax, h[i] - X.hhold[i]);
    hmax = std::fmax(hmax, h[i]);
    if (mybox)
      for (int k = 0; k < 3; k++) {
        out[k] = std::fmax(out[k], mybox[k] - x[i][k]);
        out[3 + k] = std::fmax(out[3 + k], x[i][k] - mybox[3 + k]);
      }
  }
  // every rank's values (those of the ghost test too), and the maxima of the first three
  constexpr int W = 9;
  const int np = comm->nprocs;
  double loc[W] = {std::sqrt(dmax), dhmax, hmax};
  for (int k = 0; k < 6; k++) loc[3 + k] = out[k];
  rank_moves.resize(W * static_cast<size_t>(np));
  MPI_Allgather(loc, W, MPI_DOUBLE, rank_moves.data(), W, MPI_DOUBLE, world);
  double all[3] = {0.0, 0.0, 0.0};
  for (int r = 0; r < np; r++)
    for (int k = 0; k < 3; k++) all[k] = std::fmax(all[k], rank_moves[W * r + k]);
  if (hstop_at > 0.0 && all[2] > hstop_at * pair->h_cap() && !hstopped) {
    // the loop ends before the next step (as fix halt); h grows by far less than the margin in one step
    timer->force_timeout();
    stopped = hstopped = true;
  }
  if (all[0] + all[1] <= 0.45 * neighbor->skin) return;
  const bool periodic = domain->xperiodic || domain->yperiodic || domain->zperiodic;
  // On several ranks the cell bound sees only each rank's local and ghost atoms. An atom that
  // was no ghost of a rank at the build was farther than the ghost cutoff from that rank's
  // sub-domain, so it meets one of its atoms only after the two together moved cutghost - 2 max h:
  // rebuild before that, whatever their relative motion (so also two bodies on two ranks that
  // approach each other, each moving as a whole).
  // Per rank (sub_boxes set): its atoms that were no ghosts of another rank against where that
  // rank's atoms can be now (reneighbor.h), so that motion far from every boundary does not count.
  const double cutghost = std::fmin(comm->cutghost[0], std::fmin(comm->cutghost[1], comm->cutghost[2]));
  const bool global_hold = comm->nprocs == 1 || 2.0 * all[0] <= 0.9 * (cutghost - 2.0 * all[2]);
  const bool per_rank = !global_hold && !sub_boxes.empty();
  if (reneigh_relative && !periodic && (global_hold || per_rank) && all[2] > 0.0) {
    bool hold = true;
    if (per_rank) {
      const PyroSPH::SubDomains sd{np, comm->me, sub_boxes.data(), rank_moves.data() + 3, W, loc[0]};
      // (0.9 of the margin, as the global bound above)
      hold = PyroSPH::ghosts_cover(nlocal, x, X.xhold, sd, cutghost, 2.0 * all[2] / 0.9);
    }
    const int nghost = atom->nghost;
    // the ghosts' records from their owners (none on one rank); local atoms are read in place
    reneigh_rec.resize(static_cast<size_t>(PyroSPH::RENEIGH_RECORD) * nghost);
    comm->forward_comm(this);
    // a pair inside its support is within h_i + h_j <= 2 max h: one cell or two adjacent ones
    const PyroSPH::DisplacementSource src{nlocal, x, X.xhold, h, X.hhold, nghost, reneigh_rec.data()};
    double bound = hold ? PyroSPH::relative_displacement_bound(src, 2.0 * all[2]) : BIG, worst;
    MPI_Allreduce(&bound, &worst, 1, MPI_DOUBLE, MPI_MAX, world);
    if (worst <= 0.9 * neighbor->skin) {
      nspared++;
      return;
    }
  }
  next_reneighbor = update->ntimestep;
  nforced++;
}

// the record of a local atom for its ghosts: x, displacement and h growth since the build. On a
// 2-d or 3-d grid of ranks a later swap passes on ghosts of an earlier one (the corners): they
// send the record their owner sent, since xhold and hhold are not carried to ghosts
int FixRotSPHIntegrate::pack_forward_comm(int n, int *list, double *buf, int, int *)
{
  Extra X = extra(atom);
  double **x = atom->x;
  const int nlocal = atom->nlocal;
  constexpr int R = PyroSPH::RENEIGH_RECORD;
  int m = 0;
  for (int k = 0; k < n; k++) {
    const int j = list[k];
    if (j >= nlocal) {
      const double *r = &reneigh_rec[static_cast<size_t>(R) * (j - nlocal)];
      for (int c = 0; c < R; c++) buf[m++] = r[c];
      continue;
    }
    for (int c = 0; c < 3; c++) buf[m++] = x[j][c];
    for (int c = 0; c < 3; c++) buf[m++] = x[j][c] - X.xhold[j][c];
    buf[m++] = atom->radius[j] - X.hhold[j];
  }
  return m;
}

void FixRotSPHIntegrate::unpack_forward_comm(int n, int first, double *buf)
{
  constexpr int R = PyroSPH::RENEIGH_RECORD;
  int m = 0;
  const int nlocal = atom->nlocal;    // ghosts only: their records from index 0
  for (int j = first; j < first + n; j++)
    for (int c = 0; c < R; c++) reneigh_rec[static_cast<size_t>(R) * (j - nlocal) + c] = buf[m++];
}

void FixRotSPHIntegrate::final_integrate()
{
  refresh();
  Extra X = extra(atom);
  const double dt = update->dt;
  double **x = atom->x, **v = atom->v, **f = atom->f;
  const double *rmass = atom->rmass;
  const int *mask = atom->mask;
  const int nlocal = atom->nlocal;
  const bool strength = pair->strength_on();
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double im = 1.0 / rmass[i];
    for (int k = 0; k < 3; k++) {
      X.v0[i][k] = v[i][k];
      const double a = f[i][k] * im;
      if (scheme == PC) {
        const double da = a - X.a[i][k];
        v[i][k] += 0.5 * da * dt;
        x[i][k] += da * dt * dt / 3.0;
      } else {
        v[i][k] += 0.5 * a * dt;
      }
    }
    st.rho[i] += 0.5 * dt * (st.drho[i] - X.drho[i]);
    st.e[i] += 0.5 * dt * (st.de[i] - X.de[i]);
    // once the predictor reached s = 1 (clamped) the particle stays fully damaged: its new rate
    // is 0 and the trapezoidal correction would otherwise pull it back below 1
    if (st.D13[i] < 1.0) st.D13[i] += 0.5 * dt * (st.dD13[i] - X.dD[i]);
    atom->radius[i] += 0.5 * dt * (st.dh[i] - X.dh[i]);
    if (strength)
      for (int k = 0; k < 6; k++) st.S[i][k] += 0.5 * dt * (st.dS[i][k] - X.dS[i][k]);
  }
  if (scheme == LEAPFROG) pair->compatible_kick_final(0.5 * dt, X.v0);
  for (int i = 0; i < nlocal; i++)
    if (mask[i] & groupbit) clamp(i);
}

void FixRotSPHIntegrate::end_of_step()
{
  if (adapt) choose_dt();
}

// dt = min(C h / c, Cd (|q| + s_q) / |dq/dt|, Ca sqrt(h / |a|), C_div / |div v|, dtmax) over
// the group; each particle with its own h and sound speed.
void FixRotSPHIntegrate::choose_dt()
{
  refresh();
  double loc[4] = {BIG, BIG, BIG, BIG};
  tagint lim_tag = 0;
  int lim_q = 0;
  local_limits(loc, lim_tag, lim_q);
  double dt = global_limit(loc, lim_tag, lim_q);
  if (dt >= BIG) return;    // nothing constrains dt (no atoms): keep it
  if (dtmin > 0.0 && dt < dtmin)
    error->all(FLERR, "fix rotsph/integrate: time step {:.6g} s fell below dtmin {:.6g} s at step {} "
                      "(cfl {:.3g}, derivatives {:.3g}, acceleration {:.3g}, divergence {:.3g}) — the run is going unstable",
               dt, dtmin, update->ntimestep, dt_cfl, dt_deriv, dt_acc, dt_div);
  if (tstop > 0.0) dt = land_on_tstop(dt);
  dt_last = dt;
  switch_dt(dt);
}

// This rank's limits of the group's atoms: loc = CFL, value-to-derivative, acceleration,
// divergence; lim_tag and lim_q: the atom and quantity that limit the value-to-derivative step.
void FixRotSPHIntegrate::local_limits(double *loc, tagint &lim_tag, int &lim_q)
{
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  const double *h = atom->radius, *rmass = atom->rmass;
  double **f = atom->f;
  const bool strength = pair->strength_on();
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    if (st.cs[i] > 0.0) loc[0] = std::fmin(loc[0], courant * h[i] / st.cs[i]);
    // OpenSPH's divergence criterion (TimeStepCriterion.cpp), on the all-pairs div v
    if (cdiv > 0.0 && st.divv[i] != 0.0) loc[3] = std::fmin(loc[3], cdiv / std::fabs(st.divv[i]));
    if (caccel > 0.0) {
      const double a = std::sqrt(f[i][0] * f[i][0] + f[i][1] * f[i][1] + f[i][2] * f[i][2]) / rmass[i];
      if (a > 0.0) loc[2] = std::fmin(loc[2], caccel * std::sqrt(h[i] / a));
    }
    if (cd > 0.0 && (!cd_group_set || (mask[i] & cd_groupbit))) {
      auto crit = [&](double q, double dq, double s, int which) {
        if (dq == 0.0) return;
        const double d = cd * (std::fabs(q) + s) / std::fabs(dq);
        if (d < loc[1]) {
          loc[1] = d;
          lim_tag = atom->tag[i];
          lim_q = which;
        }
      };
      crit(st.rho[i], st.drho[i], s_rho, 1);
      crit(st.e[i], st.de[i], s_e, 2);
      // damage: on the integrated s = D^(1/3) with scale s_D (as OpenSPH)
      if (st.dD13[i] > 0.0) crit(st.D13[i], st.dD13[i], s_D, 3);
      if (strength) {
        double n2 = 0.0, d2 = 0.0;
        for (int k = 0; k < 6; k++) {
          const double w = k < 3 ? 1.0 : 2.0;
          n2 += w * st.S[i][k] * st.S[i][k];
          d2 += w * st.dS[i][k] * st.dS[i][k];
        }
        const double intact = cd_stress_reduced ? 1.0 - std::fmin(std::fmax(st.D[i], 0.0), 1.0) : 1.0;
        if (intact > 0.0) crit(std::sqrt(n2), intact * std::sqrt(d2), s_S, 4);
      }
    }
  }
}

// The limits over all ranks (kept for output, with the atom and quantity that limit the
// value-to-derivative step); returns the step they allow, at most dtmax.
double FixRotSPHIntegrate::global_limit(const double *loc, tagint lim_tag, int lim_q)
{
  double all[4];
  MPI_Allreduce(loc, all, 4, MPI_DOUBLE, MPI_MIN, world);
  // which atom and quantity limit the value-to-derivative step (for diagnosing slow runs)
  struct {
    double v;
    int rank;
  } mine = {loc[1], comm->me}, best;
  MPI_Allreduce(&mine, &best, 1, MPI_DOUBLE_INT, MPI_MINLOC, world);
  double who[2] = {(double) lim_tag, (double) lim_q};
  MPI_Bcast(who, 2, MPI_DOUBLE, best.rank, world);
  deriv_tag = who[0];
  deriv_q = who[1];
  dt_cfl = all[0];
  dt_deriv = all[1];
  dt_acc = all[2];
  dt_div = all[3];
  double dt = std::fmin(std::fmin(all[0], all[3]), std::fmin(all[1], all[2]));
  if (dtmax > 0.0) dt = std::fmin(dt, dtmax);
  return dt;
}

// fix_modify tstop: dt shortened to land exactly on tstop; there, the run ends (as fix halt
// does, through the timer).
double FixRotSPHIntegrate::land_on_tstop(double dt)
{
  const double now = update->atime + (update->ntimestep - update->atimestep) * update->dt;
  const double left = tstop - now;
  if (left <= 1e-12 * std::fmax(std::fabs(tstop), dt)) {
    if (update->ntimestep > update->firststep) {
      timer->force_timeout();
      stopped = true;
    }
  } else if (dt >= left) {
    dt = left;
  } else if (dt > 0.5 * left) {
    dt = 0.5 * left;    // two even steps rather than a long one and a sliver
  }
  return dt;
}

// Switch dt the way fix dt/reset does: close the elapsed time, then tell every consumer.
void FixRotSPHIntegrate::switch_dt(double dt)
{
  update->update_time();
  update->dt = dt;
  update->dt_default = 0;
  if (force->pair) force->pair->reset_dt();
  for (auto &ifix : modify->get_fix_list()) ifix->reset_dt();
  output->reset_dt();
}

void FixRotSPHIntegrate::post_run()
{
  // the ghosts' records are written anew at every test; between runs (the Python side) their
  // pages go back. Not at every test: re-faulting them cost 0.06-0.08 s of the 10k phase per rank
  PyroSPH::release_pages(reneigh_rec.data(), reneigh_rec.data() + reneigh_rec.size());
  if (stopped) timer->reset_timeout();
  stopped = false;
}

// fix_modify ID tstop T (T <= 0: none)
int FixRotSPHIntegrate::modify_param(int narg, char **arg)
{
  if (strcmp(arg[0], "tstop") == 0) {
    if (narg < 2) error->all(FLERR, "fix_modify {}: 'tstop' needs a time [s]", id);
    tstop = utils::numeric(FLERR, arg[1], false, lmp);
    stopped = false;
    return 2;
  }
  return 0;
}

double FixRotSPHIntegrate::compute_scalar() { return dt_last; }

// 1 dt, 2 CFL dt, 3 derivative dt, 4 acceleration dt, 5 forced rebuilds, 6 h clamps,
// 7 atom ID and 8 quantity (1 rho, 2 e, 3 D^(1/3), 4 S) that limited the derivative dt,
// 9 divergence dt, 10 spared rebuilds, 11 hcap [m], 12 whether h passed hstop x hcap (the run
// ended there; cleared by the next set-up)
double FixRotSPHIntegrate::compute_vector(int n)
{
  switch (n) {
    case 0: return dt_last;
    case 1: return dt_cfl;
    case 2: return dt_deriv;
    case 3: return dt_acc;
    case 4: return (double) nforced;
    case 6: return deriv_tag;
    case 7: return deriv_q;
    case 8: return dt_div;
    case 9: return (double) nspared;
    case 10: return pair ? pair->h_cap() : 0.0;
    case 11: return hstopped ? 1.0 : 0.0;
    case 5: {
      double loc = (double) nclamped, all;
      MPI_Allreduce(&loc, &all, 1, MPI_DOUBLE, MPI_SUM, world);
      return all;
    }
    default: return 0.0;
  }
}
