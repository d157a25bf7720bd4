// pyrotsph: fix rotsph/flaws — Weibull flaws of one brittle body (the atoms of the fix group),
// drawn once, when the fix is first initialised (Benz & Asphaug 1994; see fracture.h and
// docs/fix_rotsph_flaws.md). Per atom it fills i_nflaws, d_eps_min, d_eps_max and d_h_flaw = h at assignment (fix
// ROTSPH_FLAWS).
// The draw is done on rank 0 in the order of the atom IDs, so it depends only on the seed.
#ifndef PYROTSPH_FIX_ROTSPH_FLAWS_H
#define PYROTSPH_FIX_ROTSPH_FLAWS_H

#include "fix.h"

#include <cstdint>
#include <vector>

namespace LAMMPS_NS {

class FixRotSPHFlaws : public Fix {
 public:
  FixRotSPHFlaws(class LAMMPS *, int, char **);
  void post_constructor() override;
  int setmask() override;
  void init() override;
  double compute_vector(int) override;

 protected:
  uint64_t seed = 0;
  double volume_set = 0.0;    // 0 = sum of m / rho over the group
  bool assigned = false;
  // 1 flaws, 2 particles, 3 volume [m^3], 4 weakest strain, 5 strongest strain, 6 k, 7 m,
  // 8 wall time of the draw [s]
  double info[8] = {0, 0, 0, 0, 0, 0, 0, 0};

  // the body of the fix group: this rank's atoms (IDs, local indices), the group's size, its
  // volume [m^3] and Weibull constants k [1/m^3] and m
  struct Body {
    std::vector<tagint> tags;
    std::vector<int> local;
    bigint ntot = 0;
    double V = 0.0, k = 0.0, m = 0.0;
  };
  void assign();
  void measure(const class PairRotSPHSolid &pair, Body &b);
  std::vector<tagint> gather_tags(const Body &b, std::vector<int> &counts, std::vector<int> &displs);
  std::vector<double> draw(const Body &b, const std::vector<tagint> &alltags, double *stats, double t0) const;
  void scatter(const Body &b, const std::vector<double> &result, const std::vector<int> &counts,
               const std::vector<int> &displs);
  void report(const Body &b, const double *stats, double secs);
};

}    // namespace LAMMPS_NS
#endif
