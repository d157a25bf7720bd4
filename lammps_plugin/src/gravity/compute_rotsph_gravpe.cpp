// pyrotsph: compute rotsph/gravpe (see docs/fix_rotsph_gravity.md).
#include "compute_rotsph_gravpe.h"

#include "error.h"
#include "fix_rotsph_gravity.h"
#include "modify.h"
#include "update.h"

using namespace LAMMPS_NS;

ComputeRotSPHGravPE::ComputeRotSPHGravPE(LAMMPS *lmp, int narg, char **arg) : Compute(lmp, narg, arg)
{
  if (narg != 4) error->all(FLERR, "compute rotsph/gravpe: expected 'compute ID group rotsph/gravpe FIX-ID' (a fix rotsph/gravity)");
  fix_id = arg[3];
  scalar_flag = 1;
  extscalar = 1;
}

void ComputeRotSPHGravPE::init()
{
  Fix *f = modify->get_fix_by_id(fix_id);
  if (!f) error->all(FLERR, "compute rotsph/gravpe: no fix with ID '{}'", fix_id);
  grav = dynamic_cast<FixRotSPHGravity *>(f);
  if (!grav) error->all(FLERR, "compute rotsph/gravpe: fix '{}' is not a fix rotsph/gravity", fix_id);
}

// The energy of the fix's last evaluation (every step, unless the fix re-uses its field).
double ComputeRotSPHGravPE::compute_scalar()
{
  invoked_scalar = update->ntimestep;
  if (!grav) init();    // read before any run since the compute was defined (Python, variables)
  scalar = grav->compute_scalar();
  return scalar;
}
