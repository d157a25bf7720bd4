// pyrotsph: the per-atom SPH state, kept in LAMMPS custom per-atom arrays (fix property/atom),
// so it migrates with atoms, is written by dumps and read from Python (numpy.extract_atom).
//   state (ghost yes):  d_rho [kg/m^3], d_e [J/kg], d2_S 6 [Pa] (xx yy zz xy xz yz), d_D [-]
//   derivatives:        d_drho, d_de, d2_dS 6, d_dD, d_dh  (per second)
//   diagnostics:        d_p [Pa], d_cs [m/s], d_divv [1/s]
//   fracture:           d_D13 = D^(1/3) (the integrated damage variable), d_dD13 its rate;
//                       d_dD is then dD/dt = 3 s^2 ds/dt (diagnostic)
// The smoothing length h [m] is atom->radius (atom_style sphere), so a size neighbour list
// holds exactly the pairs within the symmetrised kernel support h_i + h_j (+ skin).
#ifndef PYROTSPH_STATE_H
#define PYROTSPH_STATE_H

namespace LAMMPS_NS {
class LAMMPS;
}

namespace PyroSPH {

struct StateView {
  double *rho = nullptr, *e = nullptr, **S = nullptr, *D = nullptr;
  double *drho = nullptr, *de = nullptr, **dS = nullptr, *dD = nullptr, *dh = nullptr;
  double *p = nullptr, *cs = nullptr, *divv = nullptr;
  double *D13 = nullptr, *dD13 = nullptr;    // s = D^(1/3) (integrated; D = s^3) and ds/dt
  // Create the arrays (once per LAMMPS instance) if they do not exist yet.
  static void ensure(LAMMPS_NS::LAMMPS *lmp);
  // Look the arrays up again (their addresses change when LAMMPS grows them).
  void refresh(LAMMPS_NS::LAMMPS *lmp);
};

// Give the pages of the per-atom custom arrays past their live slots back to the system: past
// nlocal for those that ghosts do not carry (not `ghost yes`), past nlocal + nghost for the
// others. LAMMPS's fix property/atom zeroes each array up to nmax whenever it grows, and nmax
// covers the ghost slots (a third to a half of them on 2 ranks) and a margin of up to 16,384
// slots, which no code reads. A released page reads as zeros again, the value property/atom
// gives a new slot. Call after atoms moved (a neighbour rebuild). The state arrays that the
// pair style writes for ghosts (p, c_s: `ghost_written` in state.cpp's table) count as carried.
void release_free_slots(LAMMPS_NS::LAMMPS *lmp);

}    // namespace PyroSPH
#endif
