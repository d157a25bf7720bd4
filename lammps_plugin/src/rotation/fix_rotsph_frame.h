// pyrotsph: fix rotsph/frame — inertial forces of a frame rotating at a constant angular
// velocity Omega about an origin: centrifugal -Omega x (Omega x (r - o)) and Coriolis -2 Omega x v.
#ifndef PYROTSPH_FIX_ROTSPH_FRAME_H
#define PYROTSPH_FIX_ROTSPH_FRAME_H

#include "fix.h"

namespace LAMMPS_NS {

class FixRotSPHFrame : public Fix {
 public:
  FixRotSPHFrame(class LAMMPS *, int, char **);
  int setmask() override;
  void init() override;
  void setup(int) override;
  void post_force(int) override;
  double compute_vector(int) override;

 protected:
  double omega[3] = {0, 0, 0};     // [rad/s]
  double origin[3] = {0, 0, 0};    // [m]
};

}    // namespace LAMMPS_NS
#endif
