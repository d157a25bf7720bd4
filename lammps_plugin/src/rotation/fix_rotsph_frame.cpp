// pyrotsph: fix rotsph/frame (see docs/fix_rotsph_frame.md).
#include "fix_rotsph_frame.h"

#include "atom.h"
#include "error.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <string>

using namespace LAMMPS_NS;
using namespace FixConst;

FixRotSPHFrame::FixRotSPHFrame(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  vector_flag = 1;
  size_vector = 3;
  global_freq = 1;
  extvector = 0;
  bool have_omega = false;
  for (int i = 3; i < narg; i++) {
    const std::string k = arg[i];
    if (k == "omega" || k == "origin") {
      if (i + 3 >= narg) error->all(FLERR, "fix rotsph/frame: '{}' needs 3 values", k);
      double *dst = (k == "omega") ? omega : origin;
      for (int c = 0; c < 3; c++) dst[c] = utils::numeric(FLERR, arg[++i], false, lmp);
      have_omega |= (k == "omega");
    } else
      error->all(FLERR, "fix rotsph/frame: unknown keyword '{}'", k);
  }
  if (!have_omega) error->all(FLERR, "fix rotsph/frame: missing 'omega wx wy wz' (frame angular velocity, rad/s)");
  for (int c = 0; c < 3; c++)
    if (!std::isfinite(omega[c]) || !std::isfinite(origin[c]))
      error->all(FLERR, "fix rotsph/frame: omega and origin must be finite");
}

int FixRotSPHFrame::setmask() { return POST_FORCE; }

void FixRotSPHFrame::init()
{
  if (!atom->rmass_flag) error->all(FLERR, "fix rotsph/frame needs per-atom masses (atom_style sphere)");
}

void FixRotSPHFrame::setup(int vflag) { post_force(vflag); }

void FixRotSPHFrame::post_force(int)
{
  double **x = atom->x, **v = atom->v, **f = atom->f;
  const double *m = atom->rmass;
  const int *mask = atom->mask;
  const double wx = omega[0], wy = omega[1], wz = omega[2];
  for (int i = 0; i < atom->nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double rx = x[i][0] - origin[0], ry = x[i][1] - origin[1], rz = x[i][2] - origin[2];
    // Omega x r, then Omega x (Omega x r)
    const double cx = wy * rz - wz * ry, cy = wz * rx - wx * rz, cz = wx * ry - wy * rx;
    const double ccx = wy * cz - wz * cy, ccy = wz * cx - wx * cz, ccz = wx * cy - wy * cx;
    // Omega x v
    const double vx = wy * v[i][2] - wz * v[i][1], vy = wz * v[i][0] - wx * v[i][2],
                 vz = wx * v[i][1] - wy * v[i][0];
    f[i][0] += m[i] * (-ccx - 2.0 * vx);
    f[i][1] += m[i] * (-ccy - 2.0 * vy);
    f[i][2] += m[i] * (-ccz - 2.0 * vz);
  }
}

double FixRotSPHFrame::compute_vector(int n) { return omega[n]; }
