// pyrotsph: pair_style rotsph/spheres — no forces; it only gives LAMMPS a neighbour reach that
// fits hard spheres of the N-body phase (size-based list, pairs within r_i + r_j + skin), so
// that fix rotsph/merge can find touching spheres. The reach is fixed at the start of each run:
// 2 * growth * (largest radius), to leave room for mergers to grow during the run.
// See docs/fix_rotsph_merge.md.
#ifndef PYROTSPH_PAIR_ROTSPH_SPHERES_H
#define PYROTSPH_PAIR_ROTSPH_SPHERES_H

#include "pair.h"

namespace LAMMPS_NS {

class PairRotSPHSpheres : public Pair {
 public:
  PairRotSPHSpheres(class LAMMPS *);
  ~PairRotSPHSpheres() override;
  void compute(int, int) override;
  void settings(int, char **) override;
  void coeff(int, char **) override;
  void init_style() override;
  double init_one(int, int) override;
  void *extract(const char *, int &) override;

 protected:
  double growth = 1.26;    // reach = 2 growth r_max: the largest sphere may double its volume
  double rmax = 0.0;       // largest radius at the last init [m]
  void allocate();
};

}    // namespace LAMMPS_NS
#endif
