// pyrotsph: fix rotsph/stabilize (see docs/fix_rotsph_stabilize.md).
#include "fix_rotsph_stabilize.h"

#include "atom.h"
#include "error.h"
#include "group.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <string>

using namespace LAMMPS_NS;
using namespace FixConst;

FixRotSPHStabilize::FixRotSPHStabilize(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  scalar_flag = 1;
  vector_flag = 1;
  size_vector = 3;
  global_freq = 1;
  extscalar = 0;
  extvector = 0;
  bool have_time = false;
  for (int i = 3; i < narg; i++) {
    const std::string k = arg[i];
    auto need = [&](int n) {
      if (i + n >= narg) error->all(FLERR, "fix rotsph/stabilize: '{}' needs {} value(s)", k, n);
    };
    if (k == "omega") {
      need(3);
      for (int c = 0; c < 3; c++) omega[c] = utils::numeric(FLERR, arg[++i], false, lmp);
    } else if (k == "delta") {
      need(1);
      delta0 = utils::numeric(FLERR, arg[++i], false, lmp);
      if (!(delta0 >= 0.0)) error->all(FLERR, "fix rotsph/stabilize: delta must be >= 0 [1/s], got {}", delta0);
    } else if (k == "time") {
      need(1);
      duration = utils::numeric(FLERR, arg[++i], false, lmp);
      if (!(duration > 0.0)) error->all(FLERR, "fix rotsph/stabilize: time must be > 0 [s], got {}", duration);
      have_time = true;
    } else if (k == "start") {    // a resumed stabilisation: delta decays from this time [s]
      need(1);
      t_start = utils::numeric(FLERR, arg[++i], false, lmp);
      if (!(t_start >= 0.0) || !std::isfinite(t_start))
        error->all(FLERR, "fix rotsph/stabilize: start must be a finite time >= 0 [s], got {}", t_start);
    } else
      error->all(FLERR, "fix rotsph/stabilize: unknown keyword '{}'", k);
  }
  if (!have_time) error->all(FLERR, "fix rotsph/stabilize: missing 'time T' (length of the stabilisation phase, s)");
  for (int c = 0; c < 3; c++)
    if (!std::isfinite(omega[c])) error->all(FLERR, "fix rotsph/stabilize: omega must be finite, got {}", omega[c]);
}

int FixRotSPHStabilize::setmask() { return END_OF_STEP; }

void FixRotSPHStabilize::init()
{
  if (!atom->rmass_flag) error->all(FLERR, "fix rotsph/stabilize needs per-atom masses (atom_style sphere)");
}

void FixRotSPHStabilize::setup(int)
{
  if (t_start < 0.0) t_start = update->atime + (update->ntimestep - update->atimestep) * update->dt;
  measure_and_damp(false);
}

void FixRotSPHStabilize::end_of_step() { measure_and_damp(true); }

void FixRotSPHStabilize::measure_and_damp(bool damp)
{
  const double t = update->atime + (update->ntimestep - update->atimestep) * update->dt;
  delta_now = delta0 * (1.0 - (t - t_start) / duration);
  if (delta_now < 0.0) delta_now = 0.0;
  const double mass = group->mass(igroup);
  double xcm[3], vcm[3];
  group->xcm(igroup, mass, xcm);
  group->vcm(igroup, mass, vcm);
  double **x = atom->x, **v = atom->v;
  const double *m = atom->rmass;
  const int *mask = atom->mask;
  const double fac = 1.0 / (1.0 + delta_now * update->dt);
  double loc[2] = {0.0, 0.0};    // sum m |v - v_bulk|^2, sum m |omega x r|^2
  for (int i = 0; i < atom->nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double rx = x[i][0] - xcm[0], ry = x[i][1] - xcm[1], rz = x[i][2] - xcm[2];
    const double b[3] = {vcm[0] + omega[1] * rz - omega[2] * ry, vcm[1] + omega[2] * rx - omega[0] * rz,
                         vcm[2] + omega[0] * ry - omega[1] * rx};
    double d2 = 0.0, r2 = 0.0;
    for (int c = 0; c < 3; c++) {
      const double dv = v[i][c] - b[c];
      d2 += dv * dv;
      r2 += (b[c] - vcm[c]) * (b[c] - vcm[c]);
      if (damp) v[i][c] = b[c] + dv * fac;
    }
    loc[0] += m[i] * d2;
    loc[1] += m[i] * r2;
  }
  double all[2];
  MPI_Allreduce(loc, all, 2, MPI_DOUBLE, MPI_SUM, world);
  rms_dev = mass > 0.0 ? std::sqrt(all[0] / mass) : 0.0;
  rel_dev = all[1] > 0.0 ? std::sqrt(all[0] / all[1]) : rms_dev;
}

// scalar: the convergence measure, rms |v - v_bulk| / rms |omega x r| (or the rms speed in m/s
// when omega = 0); vector: (1) rms |v - v_bulk| [m/s], (2) the relative measure, (3) delta [1/s]
double FixRotSPHStabilize::compute_scalar() { return rel_dev; }

double FixRotSPHStabilize::compute_vector(int n)
{
  return n == 0 ? rms_dev : n == 1 ? rel_dev : delta_now;
}
