// pyrotsph: fix rotsph/stabilize — the stabilisation phase of a rotating target: velocities
// relative to the bulk motion (v_cm + omega x (r - r_cm)) are damped each step by
// v <- v_bulk + (v - v_bulk) / (1 + delta dt), with delta falling linearly to zero over the phase.
#ifndef PYROTSPH_FIX_ROTSPH_STABILIZE_H
#define PYROTSPH_FIX_ROTSPH_STABILIZE_H

#include "fix.h"

namespace LAMMPS_NS {

class FixRotSPHStabilize : public Fix {
 public:
  FixRotSPHStabilize(class LAMMPS *, int, char **);
  int setmask() override;
  void init() override;
  void setup(int) override;
  void end_of_step() override;
  double compute_scalar() override;
  double compute_vector(int) override;

 protected:
  double omega[3] = {0, 0, 0};    // bulk rotation [rad/s]
  double delta0 = 0.01;           // damping coefficient at the start [1/s]
  double duration = 0.0;          // phase length T [s]; delta = delta0 (1 - t/T)
  double t_start = -1.0;
  double rms_dev = 0.0, rel_dev = 0.0, delta_now = 0.0;
  void measure_and_damp(bool damp);
};

}    // namespace LAMMPS_NS
#endif
