// pyrotsph: fix rotsph/merge — collisions of hard spheres in the N-body (reaccumulation) phase:
// merge when slower than the mutual escape speed and the merger spins sub-critically, else an
// inelastic bounce; overlaps (after the hand-off, or created by mergers) pass, merge or repel.
// Absorbed spheres are neutralised in-run (moved to a 'dead' group, out of every other group);
// delete them between runs. The physics is in hard_sphere.h. See docs/fix_rotsph_merge.md.
// One class, several files: fix_rotsph_merge.cpp (the style), merge_search.cpp (candidate
// pairs), merge_events.cpp (the events within a step), merge_rules.cpp (the decision for a
// pair and the application of the list search's events).
#ifndef PYROTSPH_FIX_ROTSPH_MERGE_H
#define PYROTSPH_FIX_ROTSPH_MERGE_H

#include "fix.h"
#include "hard_sphere.h"

#include <cstdint>
#include <set>
#include <string>
#include <utility>
#include <vector>

namespace LAMMPS_NS {

class FixRotSPHMerge : public Fix {
 public:
  FixRotSPHMerge(class LAMMPS *, int, char **);
  ~FixRotSPHMerge() override;
  int setmask() override;
  void init() override;
  void init_list(int, class NeighList *) override;
  void setup(int) override;
  void setup_post_neighbor() override;
  void post_neighbor() override;
  void end_of_step() override;
  void post_run() override;
  int pack_forward_comm(int, int *, double *, int, int *) override;
  void unpack_forward_comm(int, int, double *) override;
  double compute_vector(int) override;
  double memory_usage() override;

  enum Overlap { PASS, GLUE, MERGE, REPEL };
  enum Search { LIST, SWEPT };
  enum Kind { K_MERGE, K_OVMERGE, K_BOUNCE, K_REPEL };

 protected:
  // settings
  double G = 6.674e-11, fv = 1.0, fw = 1.0, en = 0.5, et = 1.0;
  Overlap overlap = PASS;
  Search search = LIST;
  int maxrounds = 16;
  double allowed2 = 1e-4;    // squared allowed relative overlap of a contact (OpenSPH collision.allowed_overlap 0.01)
  int cascade = 100;    // search swept: most event passes per step (OpenSPH: collision.max_bounces 100; 1 = former)
  bool outgrow_stop = true;
  // bounce no: a colliding pair that fails the merge tests gets no hard-sphere bounce (a pair
  // force, e.g. pair granular, handles the contact); it is remembered (IDs, lower first) while it
  // overlaps, so the tests are applied once per contact, at its start (search swept only)
  bool bounce = true;
  std::set<std::pair<tagint, tagint>> contacts;
  std::string dead_name = "dead";
  int deadbit = 0;

  class NeighList *list = nullptr;

  struct Cand {
    int i, j;             // local/ghost indices, i = lower atom ID
    double tau;           // contact time within the next step (0 for overlaps)
    tagint ta, tb;        // atom IDs, ta < tb
    int kind;
  };
  std::vector<Cand> cand;
  std::vector<char> accepted;
  // the order of events: earlier contact, then lower IDs
  static bool earlier(const Cand &a, const Cand &b)
  {
    if (a.tau != b.tau) return a.tau < b.tau;
    if (a.ta != b.ta) return a.ta < b.ta;
    return a.tb < b.tb;
  }

  // per-atom scratch (local + ghost)
  int nmax = 0;
  double **ft = nullptr;       // force (0..2) and torque (3..5) of ghosts, from their owners
  double *best = nullptr;      // ID of the preferred partner this round (0 = none), as a double
  int *matched = nullptr;      // 1 once in an event this step
  double **xhold = nullptr;    // positions at the last neighbour-list build (local atoms)
  int nhold = 0;
  int commflag = 0;

  // counters (global, cumulative since the fix was defined)
  bigint n_merge = 0, n_ovmerge = 0, n_bounce = 0, n_pass = 0, n_repel = 0, n_defer = 0, n_stop = 0;
  double m_absorbed = 0.0;
  double rmax_live = 0.0;
  double step_counts[6] = {0, 0, 0, 0, 0, 0};    // this step, this rank: merges, bounces, overlap
                                                 // merges, repels, deferred, absorbed mass
  bigint n_pass_step = 0;
  bool stopped_this_run = false, warned = false;

  // search swept: every rank gathers all live spheres (ordered by atom ID), finds the pairs whose
  // swept volumes over the step meet (grid of path segments), matches and evaluates them all
  // itself and updates the atoms it owns: no neighbour list, no reach, no ghosts needed
  struct GSphere {
    double x[3], v[3], w[3], f[3], t[3], m, r;
    tagint tag;
    double tev;       // this step: time of its latest event within the step (-1: none yet) [s]
    bool virt;        // this step: it bounced, its start position is virtual (the bounce's drift back)
    tagint partner;   // this step: the sphere it last bounced off (0: none)
  };
  std::vector<GSphere> gs;                 // gathered live spheres, sorted by ID
  std::vector<int> gcounts, gdispls;
  std::vector<std::pair<int, int>> gpairs; // candidate pairs (indices into gs, a < b)
  double search_pairs = 0.0, search_prims = 0.0;    // last step: pairs tested, path segments

  // forward communication: the state of the ghosts (the fix's own), or one value per atom
  static constexpr int COMM_STATE = 15, COMM_ONE = 1;
  enum { CF_STATE, CF_MATCHED, CF_BEST };

  // fix_rotsph_merge.cpp: the style; the constructor's keywords, by group (true: taken)
  bool rule_keyword(int narg, char **arg, int &i);
  bool mode_keyword(int narg, char **arg, int &i);
  bool search_keyword(int narg, char **arg, int &i);
  bool absorbed_keyword(int narg, char **arg, int &i);
  void grow();
  PyroSPH::Sphere load(int i) const;
  void store(int i, const PyroSPH::Sphere &s);
  void bookkeeping(int any_change);
  double reach_needed(double rmax) const;
  void check_reach(bool at_setup);
  // merge_search.cpp: candidate pairs (search list: the size list; search swept: gathered spheres)
  void find_candidates();
  void gather_live();
  void swept_pairs();
  // merge_events.cpp: the events within a step (matching; the passes of the swept search)
  void match();
  void swept_step();
  //   one pass: collect the events, order and match them, carry them out one after the other
  //   (out: the spheres absorbed or repelled in this pass, by index into gs)
  bool swept_pass(int pass, std::vector<char> &out);
  void swept_collect(int pass);
  void swept_match(int pass);
  bool swept_events(int pass, std::vector<char> &out);
  bool swept_recheck(const Cand &c, const std::vector<char> &out, double &tau, int &kind) const;
  void swept_merge(const Cand &c, int kind, double tau, std::vector<char> &out);
  void swept_bounce(const Cand &c, double tau);
  void swept_moved(int i, GSphere &g, const PyroSPH::Sphere &s, tagint other, double tau);
  void swept_repel(const Cand &c, std::vector<char> &out);
  //   the gathered spheres as Spheres, their local atoms; bounce no: fitted mergers, contacts
  PyroSPH::Sphere gsphere(int a) const;
  int owned(tagint t) const;
  PyroSPH::Sphere fitted_merger(int a, int b, const PyroSPH::Sphere &A, const PyroSPH::Sphere &B) const;
  bool merger_fits(int a, int b, const PyroSPH::Sphere &A, const PyroSPH::Sphere &B) const;
  void forget_contacts(tagint ta, tagint tb);
  // merge_rules.cpp: the decision for a pair, and the list search's application of the events
  int classify(const PyroSPH::Sphere &A, const PyroSPH::Sphere &B, double dt, double &tau, bool &pass) const;
  void apply();
  void apply_merge(const Cand &q, bigint &dm, bigint &dov, double &dmass);
  void apply_bounce(const Cand &q, bigint &db);
  void apply_repel(const Cand &q, bigint &dr);
};

}    // namespace LAMMPS_NS
#endif
