// pyrotsph: compute rotsph/gravpe — the gravitational potential energy [J] of the group of a
// fix rotsph/gravity (pairs counted once), as a compute for thermo, variables and Python.
#ifndef PYROTSPH_COMPUTE_ROTSPH_GRAVPE_H
#define PYROTSPH_COMPUTE_ROTSPH_GRAVPE_H

#include "compute.h"

#include <string>

namespace LAMMPS_NS {

class ComputeRotSPHGravPE : public Compute {
 public:
  ComputeRotSPHGravPE(class LAMMPS *, int, char **);
  void init() override;
  double compute_scalar() override;

 protected:
  std::string fix_id;
  class FixRotSPHGravity *grav = nullptr;
};

}    // namespace LAMMPS_NS
#endif
