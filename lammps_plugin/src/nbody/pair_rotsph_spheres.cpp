// pyrotsph: pair_style rotsph/spheres (see docs/fix_rotsph_merge.md).
#include "pair_rotsph_spheres.h"

#include "atom.h"
#include "error.h"
#include "memory.h"
#include "neighbor.h"
#include "utils.h"

#include <cmath>
#include <cstring>
#include <string>

using namespace LAMMPS_NS;

PairRotSPHSpheres::PairRotSPHSpheres(LAMMPS *lmp) : Pair(lmp)
{
  single_enable = 0;
  restartinfo = 0;
  one_coeff = 1;
  no_virial_fdotr_compute = 1;
}

PairRotSPHSpheres::~PairRotSPHSpheres()
{
  if (allocated) {
    memory->destroy(setflag);
    memory->destroy(cutsq);
  }
}

void PairRotSPHSpheres::allocate()
{
  allocated = 1;
  const int n = atom->ntypes;
  memory->create(setflag, n + 1, n + 1, "pair:setflag");
  memory->create(cutsq, n + 1, n + 1, "pair:cutsq");
  for (int i = 0; i <= n; i++)
    for (int j = 0; j <= n; j++) setflag[i][j] = 0;
}

// No forces: the spheres interact by gravity (fix rotsph/gravity) and collisions (fix rotsph/merge).
void PairRotSPHSpheres::compute(int eflag, int vflag) { ev_init(eflag, vflag); }

void PairRotSPHSpheres::settings(int narg, char **arg)
{
  for (int i = 0; i < narg; i++) {
    const std::string k = arg[i];
    if (k == "growth") {
      if (i + 1 >= narg) error->all(FLERR, "pair_style rotsph/spheres: keyword 'growth' is missing its value");
      growth = utils::numeric(FLERR, arg[++i], false, lmp);
      if (!(growth >= 1.0) || !std::isfinite(growth))
        error->all(FLERR, "pair_style rotsph/spheres: 'growth' must be >= 1 (reach = 2 growth r_max), got {}", growth);
    } else
      error->all(FLERR, "pair_style rotsph/spheres: unknown keyword '{}' (growth)", k);
  }
}

void PairRotSPHSpheres::coeff(int narg, char **arg)
{
  if (narg != 2) error->all(FLERR, "pair_coeff for rotsph/spheres takes only the two type ranges (pair_coeff * *)");
  if (!allocated) allocate();
  int ilo, ihi, jlo, jhi;
  utils::bounds(FLERR, arg[0], 1, atom->ntypes, ilo, ihi, error);
  utils::bounds(FLERR, arg[1], 1, atom->ntypes, jlo, jhi, error);
  int count = 0;
  for (int i = ilo; i <= ihi; i++)
    for (int j = std::max(jlo, i); j <= jhi; j++) {
      setflag[i][j] = 1;
      count++;
    }
  if (count == 0) error->all(FLERR, "pair_coeff for rotsph/spheres: no atom types in range");
}

void PairRotSPHSpheres::init_style()
{
  if (!atom->radius_flag || !atom->rmass_flag)
    error->all(FLERR, "pair_style rotsph/spheres needs per-atom radius and mass (atom_style sphere)");
  // The same request as fix rotsph/merge's, so LAMMPS builds one list and the fix copies it.
  neighbor->add_request(this, NeighConst::REQ_SIZE | NeighConst::REQ_NEWTON_OFF);
  double r = 0.0;
  for (int i = 0; i < atom->nlocal; i++) r = std::fmax(r, atom->radius[i]);
  MPI_Allreduce(&r, &rmax, 1, MPI_DOUBLE, MPI_MAX, world);
  if (atom->natoms > 0 && !(rmax > 0.0))
    error->all(FLERR, "pair_style rotsph/spheres: the spheres need radii > 0 (largest radius is {})", rmax);
}

double PairRotSPHSpheres::init_one(int, int) { return 2.0 * growth * (rmax > 0.0 ? rmax : 1.0); }

void *PairRotSPHSpheres::extract(const char *str, int &dim)
{
  dim = 0;
  if (strcmp(str, "rmax") == 0) return &rmax;
  return nullptr;
}
