// pyrotsph: fix rotsph/integrate — time integration of the SPH state (x, v, rho, e, S, D, h):
// the predictor-corrector of the method (default) or kick-drift-kick leapfrog, with an adaptive
// time step from the CFL condition, the value-to-derivative criterion, an acceleration
// criterion and (optional) the divergence criterion. It also decides when the neighbour list is
// rebuilt: from the growth of h and the particles' relative displacements (reneighbor.h; LAMMPS
// checks absolute displacement only), or with `reneighbor absolute` from the largest displacement.
#ifndef PYROTSPH_FIX_ROTSPH_INTEGRATE_H
#define PYROTSPH_FIX_ROTSPH_INTEGRATE_H

#include "fix.h"
#include "state.h"

#include <vector>

namespace LAMMPS_NS {

class FixRotSPHIntegrate : public Fix {
 public:
  FixRotSPHIntegrate(class LAMMPS *, int, char **);
  void post_constructor() override;
  int setmask() override;
  void init() override;
  void setup(int) override;
  void setup_post_neighbor() override;
  void post_neighbor() override;
  void initial_integrate(int) override;
  void post_integrate() override;
  void final_integrate() override;
  void end_of_step() override;
  void post_run() override;
  int modify_param(int, char **) override;
  double compute_scalar() override;
  double compute_vector(int) override;
  int pack_forward_comm(int, int *, double *, int, int *) override;
  void unpack_forward_comm(int, int, double *) override;

 protected:
  enum { PC, LEAPFROG } scheme = PC;
  bool adapt = true;
  double courant = 0.25, cd = 0.2, caccel = 0.25;
  double cdiv = 0.0;    // divergence criterion dt <= cdiv / |div v| (0 = off; OpenSPH 0.005)
  double dtmax = 0.0, dtmin = 0.0;    // 0 = no limit
  double s_rho = 100.0, s_e = 1.0, s_S = 1.0e5, s_D = 0.03;    // value-to-derivative scales
  int cd_groupbit = 0;
  bool cd_group_set = false;
  // the stress's value-to-derivative criterion on the damage-reduced rate (1 - D) dS/dt: the
  // force sees S capped at (1 - D) Y, so a nearly broken particle's Hooke rate, undone by the
  // cap every step, does not set the step (keyword cd_stress reduced; default full)
  bool cd_stress_reduced = false;
  class PairRotSPHSolid *pair = nullptr;
  PyroSPH::StateView st;
  // last step's criteria (for output)
  double dt_cfl = 0, dt_deriv = 0, dt_acc = 0, dt_div = 0, dt_last = 0;
  bigint nforced = 0, nclamped = 0;
  // neighbour-list trigger: relative displacements per cell pair (default), or the largest
  // displacement (`reneighbor absolute`; also where the box is periodic). nspared: steps at
  // which the largest displacement would have rebuilt the list and the relative bound did not.
  bool reneigh_relative = true;
  bigint nspared = 0;
  std::vector<double> reneigh_rec;    // x, d, dh of the ghost atoms, from their owners (reneighbor.h)
  double deriv_tag = 0, deriv_q = 0;    // atom and quantity that limited the derivative dt
  double tstop = -1.0;    // fix_modify ID tstop T: land on T exactly and end the run there
  bool stopped = false;
  // keyword hstop F: end the run after the step at which the largest h passed F hcap (0 = off),
  // so that the caller sets up again (a new hcap and ghost reach) before h meets the cap
  double hstop_at = 0.0;
  bool hstopped = false;
  // the ranks' sub-domains at the last build and their atoms' largest displacements since
  // (the ghost test of reneighbor.h); empty when that test does not apply (one rank, a tiled
  // or multi-cutoff communication, a triclinic box)
  std::vector<double> sub_boxes, rank_moves;

  void refresh();
  void clamp(int i);
  void choose_dt();
  void local_limits(double *loc, tagint &lim_tag, int &lim_q);
  double global_limit(const double *loc, tagint lim_tag, int lim_q);
  double land_on_tstop(double dt);
  void switch_dt(double dt);
};

}    // namespace LAMMPS_NS
#endif
