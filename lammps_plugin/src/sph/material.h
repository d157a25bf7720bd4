// pyrotsph: a material = EOS + rheology + fracture parameters, built from a named preset and
// keyword overrides (pair_coeff arguments). Parsing and validation live here, in one place.
#ifndef PYROTSPH_MATERIAL_H
#define PYROTSPH_MATERIAL_H

#include "eos.h"
#include "rheology.h"
#include <string>
#include <vector>

namespace LAMMPS_NS {
class LAMMPS;
}

namespace PyroSPH {

struct Fracture {
  bool enabled = true;          // brittle (Benz & Asphaug) when the pair style has fracture on
  double weibull_k = 4.0e35;    // [1/m^3]
  double weibull_m = 9.0;
  double cg_frac = 0.4;         // crack speed / longitudinal sound speed
};

struct Material {
  std::string name = "basalt";
  double rho0 = 2700.0;    // reference density [kg/m^3]
  Eos eos;
  Rheology rheology;
  Fracture fracture;

  // bulk modulus [Pa] used for the longitudinal speed and Young's modulus
  double bulk_modulus() const;
  double longitudinal_speed() const;    // sqrt((K + 4 mu/3) / rho0) [m/s]
  double young_modulus() const;          // E = 9 K mu / (3K + mu) [Pa]
  std::string describe() const;
};

// Build a material from "preset [keyword value ...]" (pair_coeff args after the type range).
// Errors go through LAMMPS error->all with a message that names the problem.
Material parse_material(LAMMPS_NS::LAMMPS *lmp, int narg, char **arg);

}    // namespace PyroSPH
#endif
