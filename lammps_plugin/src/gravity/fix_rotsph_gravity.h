// pyrotsph: fix rotsph/gravity — self-gravity of the atoms of a group by a Barnes-Hut octree
// (gravity_tree.h) or by direct summation, with SPH-kernel or homogeneous-sphere softening.
// Every rank gathers (x, m, h) of all group atoms and builds the same global tree, then
// evaluates its own atoms, so results do not depend on the number of ranks.
// See docs/fix_rotsph_gravity.md.
#ifndef PYROTSPH_FIX_ROTSPH_GRAVITY_H
#define PYROTSPH_FIX_ROTSPH_GRAVITY_H

#include "fix.h"
#include "gravity_tree.h"

#include <string>
#include <vector>

namespace LAMMPS_NS {

class FixRotSPHGravity : public Fix {
 public:
  FixRotSPHGravity(class LAMMPS *, int, char **);
  void post_constructor() override;
  int setmask() override;
  void init() override;
  void setup(int) override;
  void min_setup(int) override;
  void post_force(int) override;
  void min_post_force(int) override;
  double compute_scalar() override;
  double compute_vector(int) override;
  double memory_usage() override;
  int modify_param(int, char **) override;
  void write_restart(FILE *) override;
  void restart(char *) override;

 protected:
  PyroSPH::GravityTreeOptions opt;
  double G = 6.674e-11;    // m^3 / (kg s^2)
  bool direct = false;      // method direct: O(N^2) summation
  int every = 1;            // recompute every N steps ...
  double reuse = 0.0;       // ... or when this much simulated time [s] has passed (0 = off)
  bool extrapolate = false;  // held field: a + (da/dt) (t - t_eval) instead of a
  std::string cache_name;   // per-atom array with the cached accelerations
  // cache columns: a (3); with extrapolate also da/dt (3), the evaluation time, a valid flag
  static constexpr int CACHE_X = 8;

  PyroSPH::GravityTree tree;
  bigint last_step = -1;
  bigint last_count = -1;   // group atoms at the last evaluation (a held field is stale when it changes)
  double last_time = 0.0;
  double epot = 0.0;        // total potential energy at the last evaluation [J]
  // keyword held T N E: the per-atom cache already holds the field of an evaluation at time T [s]
  // of N group atoms with potential energy E [J] (a run continued in a new instance): the first
  // set-up uses it while it is due-free, instead of evaluating
  bool held_pending = false;
  // fix_modify ID keep: the next set-up of this instance keeps the held field it has (the caller
  // changed no atom; a set-up for a new neighbour reach), re-evaluated only if due or if the
  // group's atom count changed, as between steps
  bool keep_pending = false;
  double held_time = 0.0, held_energy = 0.0;
  bigint held_count = -1;
  bigint nevals = 0;
  double nodes_per = 0.0, pairs_per = 0.0;    // interactions per atom (last evaluation)
  double t_build = 0.0, t_walk = 0.0;    // wall seconds of the last evaluation (max over ranks)
  double c_build = 0.0, c_walk = 0.0;    // the same in CPU seconds

  // gathered sources (every rank holds all group atoms)
  std::vector<double> gathered;    // GATHER_W values per group atom of every rank
  std::vector<int> counts, displs, local_idx;
  std::vector<double> acc, pot;
  int last_sources = 0, last_mine = 0;    // of the last evaluation (memory_usage)

  static constexpr int GATHER_W = 6;    // gathered values per atom: x y z m h ID

  double now() const;
  bool due() const;
  void evaluate();
  int gather_sources(int &nmine);
  void walk(int nmine);
  void sum_results(int nmine, int n);
  void store_cache(bool same_atoms);
  void apply();
};

}    // namespace LAMMPS_NS
#endif
