// pyrotsph: fix rotsph/merge (see docs/fix_rotsph_merge.md).
//
// Each step, in end_of_step (after the velocities are final):
//  1. forward comm of v, omega, f, torque, mass, radius and mask to the ghosts (the fix's own);
//  2. candidates from the size list: pairs that touch within the next step (collision: merge or
//     bounce), pairs that overlap now (overlap mode: pass, merge or repel);
//  3. a deterministic matching, so that every sphere takes part in at most one event per step:
//     rounds of "mutually preferred partner" (preference: earlier contact, then lower IDs), with
//     forward comms of the matched flags and preferences in between. The result depends only on
//     the set of candidate pairs, not on how atoms are spread over ranks;
//  4. both owners of a pair evaluate it with the same arithmetic (lower ID first) and each
//     updates its own atoms: survivor = lower ID; the absorbed sphere is neutralised in-run;
//  5. a reneighbour agreed across ranks after any event, or when spheres may move past the
//     list's skin; a run is stopped if a merger outgrows the list's reach.
//
// This file: the style itself (arguments, init/setup, the neighbour reach, end_of_step, the
// bookkeeping, communication, output). The rest of the class, one idea per file:
//   merge_search.cpp  candidate pairs: from the size list (search list); the gathered live
//                     spheres and the swept-volume pair search (search swept);
//   merge_events.cpp  the events within a step: the matching (search list) and the passes of
//                     the event queue (search swept, as OpenSPH's HardSphereSolver::collide);
//   merge_rules.cpp   the decision for a pair (merge, bounce, pass, overlap merge or repel) and
//                     the application of the accepted events (search list).
#include "fix_rotsph_merge.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "group.h"
#include "memory.h"
#include "modify.h"
#include "neighbor.h"
#include "timer.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <cstdlib>
#include <string>

using namespace LAMMPS_NS;
using namespace FixConst;
using PyroSPH::Sphere;
namespace hs = PyroSPH::hs;

namespace {
// The readers of the keyword values: each takes the value after arg[i] (i moves on to it).
struct Reader {
  Error *error;
  int narg;
  char **arg;
  const char *value(int &i, const char *key) const
  {
    if (i + 1 >= narg) error->all(FLERR, "fix rotsph/merge: keyword '{}' is missing its value", key);
    return arg[++i];
  }
  double number(int &i, const char *key) const
  {
    const char *v = value(i, key);
    if (!utils::is_double(v)) error->all(FLERR, "fix rotsph/merge: '{}' needs a number, got '{}'", key, v);
    const double x = std::strtod(v, nullptr);
    if (!std::isfinite(x)) error->all(FLERR, "fix rotsph/merge: '{}' must be finite, got '{}'", key, v);
    return x;
  }
  int count(int &i, const char *key, const char *what) const    // an integer >= 1
  {
    const char *v = value(i, key);
    if (!utils::is_integer(v) || std::atoi(v) < 1)
      error->all(FLERR, "fix rotsph/merge: '{}' must be an integer >= 1{}, got '{}'", key, what, v);
    return std::atoi(v);
  }
  double unit_interval(int &i, const char *key) const
  {
    const double x = number(i, key);
    if (x < 0.0 || x > 1.0)
      error->all(FLERR, "fix rotsph/merge: {} restitution must be in [0, 1], got {}", key, x);
    return x;
  }
};
}    // namespace

FixRotSPHMerge::FixRotSPHMerge(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  vector_flag = 1;
  size_vector = 10;
  extvector = 0;
  global_freq = 1;
  force_reneighbor = 1;
  next_reneighbor = -1;
  comm_forward = COMM_STATE;

  for (int i = 3; i < narg; i++)
    if (!rule_keyword(narg, arg, i) && !mode_keyword(narg, arg, i) && !search_keyword(narg, arg, i) &&
        !absorbed_keyword(narg, arg, i))
      error->all(FLERR, "fix rotsph/merge: unknown keyword '{}' (G, fv, fw, normal, tangential, overlap, search, absorbed, dead, rounds, cascade, allowed_overlap, outgrow, bounce)", arg[i]);
  if (!bounce && search != SWEPT)
    error->all(FLERR, "fix rotsph/merge: 'bounce no' needs 'search swept' (its memory of contacts must be the same on every rank)");
  if (igroup == 0)
    error->all(FLERR, "fix rotsph/merge: its group cannot be 'all' (absorbed spheres must leave the group); "
                      "define e.g. 'group live union all' and use it for this fix, the integrator and gravity");
  const int idead = group->find_or_create(dead_name.c_str());
  if (idead == igroup) error->all(FLERR, "fix rotsph/merge: the dead group '{}' is the fix's own group", dead_name);
  if (idead == 0) error->all(FLERR, "fix rotsph/merge: the dead group cannot be 'all'");
  deadbit = group->bitmask[idead];
}

// The keywords of the rules of a pair (merge tests, restitution, contact); false: not one of them.
bool FixRotSPHMerge::rule_keyword(int narg, char **arg, int &i)
{
  const Reader r{error, narg, arg};
  const std::string k = arg[i];
  if (k == "G") {
    G = r.number(i, "G");
    if (!(G > 0.0)) error->all(FLERR, "fix rotsph/merge: G must be > 0, got {}", G);
  } else if (k == "fv") {
    fv = r.number(i, "fv");
    if (!(fv >= 0.0)) error->all(FLERR, "fix rotsph/merge: fv (velocity merge factor) must be >= 0, got {}", fv);
  } else if (k == "fw") {
    fw = r.number(i, "fw");
    if (!(fw >= 0.0)) error->all(FLERR, "fix rotsph/merge: fw (spin merge factor) must be >= 0, got {}", fw);
  } else if (k == "normal") {
    en = r.unit_interval(i, "normal");
  } else if (k == "tangential") {
    et = r.unit_interval(i, "tangential");
  } else if (k == "allowed_overlap") {
    const double a = r.number(i, "allowed_overlap");
    if (!(a >= 0.0 && a < 1.0))
      error->all(FLERR, "fix rotsph/merge: allowed_overlap (relative overlap of a contact) must be in [0, 1), got {}", a);
    allowed2 = a * a;
  } else
    return false;
  return true;
}

// The keywords of the modes (overlaps, bounces, a merger that outgrows the reach); false: not one.
bool FixRotSPHMerge::mode_keyword(int narg, char **arg, int &i)
{
  const Reader r{error, narg, arg};
  const std::string k = arg[i];
  if (k == "overlap") {
    const std::string v = r.value(i, "overlap");
    if (v == "pass") overlap = PASS;
    else if (v == "glue") overlap = GLUE;
    else if (v == "merge") overlap = MERGE;
    else if (v == "repel") overlap = REPEL;
    else error->all(FLERR, "fix rotsph/merge: unknown overlap mode '{}' (pass, glue, merge, repel)", v);
  } else if (k == "bounce") {
    const std::string v = r.value(i, "bounce");
    if (v == "yes") bounce = true;
    else if (v == "no") bounce = false;
    else error->all(FLERR, "fix rotsph/merge: 'bounce' must be yes or no, got '{}'", v);
  } else if (k == "outgrow") {
    const std::string v = r.value(i, "outgrow");
    if (v == "stop") outgrow_stop = true;
    else if (v == "warn") outgrow_stop = false;
    else error->all(FLERR, "fix rotsph/merge: unknown outgrow action '{}' (stop, warn)", v);
  } else
    return false;
  return true;
}

// The keywords of the search and the events per step; false: not one of them.
bool FixRotSPHMerge::search_keyword(int narg, char **arg, int &i)
{
  const Reader r{error, narg, arg};
  const std::string k = arg[i];
  if (k == "search") {
    const std::string v = r.value(i, "search");
    if (v == "list") search = LIST;
    else if (v == "swept") search = SWEPT;
    else error->all(FLERR, "fix rotsph/merge: unknown search '{}' (list, swept)", v);
  } else if (k == "rounds") {
    maxrounds = r.count(i, "rounds", "");
  } else if (k == "cascade") {
    cascade = r.count(i, "cascade", " (passes per step)");
  } else
    return false;
  return true;
}

// The keywords of the absorbed spheres (their mass so far, their group); false: not one of them.
bool FixRotSPHMerge::absorbed_keyword(int narg, char **arg, int &i)
{
  const Reader r{error, narg, arg};
  const std::string k = arg[i];
  if (k == "absorbed") {
    // the absorbed-mass counter continues from this value (a resumed run adds to it in the
    // same order as the uninterrupted one)
    m_absorbed = r.number(i, "absorbed");
    if (!(m_absorbed >= 0.0)) error->all(FLERR, "fix rotsph/merge: 'absorbed' must be a mass >= 0 kg, got {}", m_absorbed);
  } else if (k == "dead") {
    dead_name = r.value(i, "dead");
  } else
    return false;
  return true;
}

FixRotSPHMerge::~FixRotSPHMerge()
{
  memory->destroy(ft);
  memory->destroy(best);
  memory->destroy(matched);
  memory->destroy(xhold);
}

int FixRotSPHMerge::setmask() { return END_OF_STEP | POST_NEIGHBOR; }

void FixRotSPHMerge::init()
{
  if (!atom->radius_flag || !atom->rmass_flag || !atom->omega_flag || !atom->torque_flag)
    error->all(FLERR, "fix rotsph/merge needs per-atom radius, mass, omega and torque (atom_style sphere)");
  if (domain->xperiodic || domain->yperiodic || domain->zperiodic)
    error->all(FLERR, "fix rotsph/merge: periodic boundaries are not supported (use e.g. 'boundary m m m')");
  if (group->find(dead_name) < 0)
    error->all(FLERR, "fix rotsph/merge: its dead group '{}' has been deleted", dead_name);
  for (auto *f : modify->get_fix_list())
    if (f->time_integrate && f->igroup == 0)
      error->all(FLERR, "fix rotsph/merge: fix {} ({}) integrates group 'all', which absorbed spheres cannot leave; "
                        "give it the merging group '{}'",
                 f->id, f->style, group->names[igroup]);
  if (search == SWEPT) {
    if (atom->map_style == Atom::MAP_NONE)
      error->all(FLERR, "fix rotsph/merge: 'search swept' needs an atom map (atom_modify map array or hash)");
    return;    // no neighbour list: the fix gathers the spheres and searches itself
  }
  // pairs within r_i + r_j + skin, stored once on each rank that owns one of the two (newton off)
  neighbor->add_request(this, NeighConst::REQ_SIZE | NeighConst::REQ_NEWTON_OFF);
}

void FixRotSPHMerge::init_list(int, NeighList *ptr) { list = ptr; }

void FixRotSPHMerge::grow()
{
  if (atom->nmax <= nmax) return;
  nmax = atom->nmax;
  memory->grow(ft, nmax, 6, "rotsph/merge:ft");
  memory->grow(best, nmax, "rotsph/merge:best");
  memory->grow(matched, nmax, "rotsph/merge:matched");
  memory->grow(xhold, nmax, 3, "rotsph/merge:xhold");
}

void FixRotSPHMerge::setup(int)
{
  grow();
  stopped_this_run = warned = false;
  const int nlocal = atom->nlocal;
  double r = 0.0;
  for (int i = 0; i < nlocal; i++)
    if (atom->mask[i] & groupbit) r = std::fmax(r, atom->radius[i]);
  MPI_Allreduce(&r, &rmax_live, 1, MPI_DOUBLE, MPI_MAX, world);
  if (search == LIST) check_reach(true);
}

void FixRotSPHMerge::setup_post_neighbor() { post_neighbor(); }

// Positions at the list build: spheres that may come within reach before the next build force one.
void FixRotSPHMerge::post_neighbor()
{
  grow();
  if (search == SWEPT) return;
  double **x = atom->x;
  nhold = atom->nlocal;
  for (int i = 0; i < nhold; i++)
    for (int k = 0; k < 3; k++) xhold[i][k] = x[i][k];
}

double FixRotSPHMerge::reach_needed(double r) const { return 2.0 * r + neighbor->skin; }

void FixRotSPHMerge::check_reach(bool at_setup)
{
  const double need = reach_needed(rmax_live), have = neighbor->cutneighmax;
  if (need <= have * (1.0 + 1e-12)) return;
  if (at_setup)
    error->all(FLERR, "fix rotsph/merge: the neighbour lists reach {} m, but spheres of radius up to {} m need "
                      "2 r_max + skin = {} m; use 'pair_style rotsph/spheres' (it sets the reach from the radii)",
               have, rmax_live, need);
  if (outgrow_stop) {
    if (stopped_this_run) return;
    n_stop++;
    if (comm->me == 0)
      utils::logmesg(lmp, "fix rotsph/merge: a merger of radius {:.6g} m outgrew the neighbour reach {:.6g} m at step {}; "
                          "stopping the run (the next run re-sizes the lists)\n",
                     rmax_live, have, update->ntimestep);
    stopped_this_run = true;
    timer->force_timeout();
  } else if (!warned) {
    n_stop++;
    warned = true;
    if (comm->me == 0)
      error->warning(FLERR, "fix rotsph/merge: a merger of radius {} m outgrew the neighbour reach {} m; "
                            "collisions of the largest spheres may be missed until the next run",
                     rmax_live, have);
  }
}

void FixRotSPHMerge::post_run()
{
  if (stopped_this_run) timer->reset_timeout();    // the next run may go on
  stopped_this_run = false;
}

Sphere FixRotSPHMerge::load(int i) const
{
  Sphere s;
  for (int k = 0; k < 3; k++) {
    s.x[k] = atom->x[i][k];
    s.v[k] = atom->v[i][k];
    s.w[k] = atom->omega[i][k];
  }
  s.m = atom->rmass[i];
  s.r = atom->radius[i];
  return s;
}

// The state of local atom i from s (the counterpart of load).
void FixRotSPHMerge::store(int i, const Sphere &s)
{
  double **x = atom->x, **v = atom->v, **omega = atom->omega;
  for (int k = 0; k < 3; k++) {
    x[i][k] = s.x[k];
    v[i][k] = s.v[k];
    omega[i][k] = s.w[k];
  }
  atom->rmass[i] = s.m;
  atom->radius[i] = s.r;
}

void FixRotSPHMerge::end_of_step()
{
  grow();
  if (search == SWEPT) {
    swept_step();
    return;
  }
  commflag = CF_STATE;
  comm->forward_comm(this);
  find_candidates();
  int nc = (int) cand.size(), ncall = 0;
  MPI_Allreduce(&nc, &ncall, 1, MPI_INT, MPI_SUM, world);
  int change = 0;
  if (ncall > 0) {
    match();
    apply();
    change = 1;
  }
  bookkeeping(change);
}


void FixRotSPHMerge::bookkeeping(int change)
{
  if (!change)
    for (double &s : step_counts) s = 0.0;
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  double **x = atom->x, **v = atom->v;
  const double dt = update->dt, half = 0.5 * neighbor->skin;
  int far = 0;
  double r = 0.0;
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    r = std::fmax(r, atom->radius[i]);
    if (i < nhold && !far) {
      const double d[3] = {x[i][0] - xhold[i][0], x[i][1] - xhold[i][1], x[i][2] - xhold[i][2]};
      // room for this step's and the next step's contact prediction
      if (std::sqrt(hs::dot(d, d)) + 2.0 * dt * std::sqrt(hs::dot(v[i], v[i])) >= half) far = 1;
    }
  }
  double loc[3] = {(double) change, (double) far, r}, all[3];
  MPI_Allreduce(loc, all, 3, MPI_DOUBLE, MPI_MAX, world);
  double sl[7] = {step_counts[0], step_counts[1], step_counts[2], step_counts[3], step_counts[4], step_counts[5],
                  (double) n_pass_step},
         sa[7];
  MPI_Allreduce(sl, sa, 7, MPI_DOUBLE, MPI_SUM, world);
  n_merge += (bigint) sa[0];
  n_bounce += (bigint) sa[1];
  n_ovmerge += (bigint) sa[2];
  n_repel += (bigint) sa[3];
  n_defer += (bigint) sa[4];
  m_absorbed += sa[5];
  n_pass += (bigint) sa[6];
  rmax_live = all[2];
  if (all[0] > 0.0 || all[1] > 0.0) next_reneighbor = update->ntimestep + 1;
  if (all[0] > 0.0) check_reach(false);
}

int FixRotSPHMerge::pack_forward_comm(int n, int *list_, double *buf, int, int *)
{
  int m = 0;
  if (commflag == CF_STATE) {
    double **v = atom->v, **omega = atom->omega, **f = atom->f, **torque = atom->torque;
    const int nlocal = atom->nlocal;
    for (int a = 0; a < n; a++) {
      const int i = list_[a];
      // a ghost passed on by a later swap (the corners of a 2-d or 3-d grid of ranks) sends the
      // force and torque its owner sent (ft), not its own slots of f and torque
      const double *fi = i < nlocal ? f[i] : ft[i], *ti = i < nlocal ? torque[i] : ft[i] + 3;
      for (int k = 0; k < 3; k++) buf[m++] = v[i][k];
      for (int k = 0; k < 3; k++) buf[m++] = omega[i][k];
      for (int k = 0; k < 3; k++) buf[m++] = fi[k];
      for (int k = 0; k < 3; k++) buf[m++] = ti[k];
      buf[m++] = atom->rmass[i];
      buf[m++] = atom->radius[i];
      buf[m++] = (double) atom->mask[i];
    }
  } else if (commflag == CF_MATCHED) {
    for (int a = 0; a < n; a++) buf[m++] = (double) matched[list_[a]];
  } else {
    for (int a = 0; a < n; a++) buf[m++] = best[list_[a]];
  }
  return m;
}

void FixRotSPHMerge::unpack_forward_comm(int n, int first, double *buf)
{
  int m = 0;
  const int last = first + n;
  if (commflag == CF_STATE) {
    double **v = atom->v, **omega = atom->omega;
    for (int i = first; i < last; i++) {
      for (int k = 0; k < 3; k++) v[i][k] = buf[m++];
      for (int k = 0; k < 3; k++) omega[i][k] = buf[m++];
      for (int k = 0; k < 6; k++) ft[i][k] = buf[m++];
      atom->rmass[i] = buf[m++];
      atom->radius[i] = buf[m++];
      atom->mask[i] = (int) buf[m++];
    }
  } else if (commflag == CF_MATCHED) {
    for (int i = first; i < last; i++) matched[i] = (int) buf[m++];
  } else {
    for (int i = first; i < last; i++) best[i] = buf[m++];
  }
}

// 1 merges (collisions and overlaps), 2 bounces, 3 passes (pair-steps of overlapping spheres let
// through), 4 merges of overlapping spheres (part of 1), 5 repels, 6 deferred events (a sphere
// already taken that step), 7 absorbed mass [kg], 8 largest radius [m], 9 neighbour reach [m],
// 10 runs stopped because a merger outgrew the reach
double FixRotSPHMerge::compute_vector(int i)
{
  switch (i) {
    case 0: return (double) n_merge;
    case 1: return (double) n_bounce;
    case 2: return (double) n_pass;
    case 3: return (double) n_ovmerge;
    case 4: return (double) n_repel;
    case 5: return (double) n_defer;
    case 6: return m_absorbed;
    case 7: return rmax_live;
    case 8: return neighbor->cutneighmax;
    default: return (double) n_stop;
  }
}

double FixRotSPHMerge::memory_usage()
{
  return (double) nmax * (6 + 1 + 3) * sizeof(double) + (double) nmax * sizeof(int) +
         (double) cand.capacity() * sizeof(Cand);
}
