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
#include "fix_rotsph_merge.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "group.h"
#include "memory.h"
#include "modify.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "timer.h"
#include "update.h"
#include "utils.h"

#include <algorithm>
#include <iterator>
#include <cmath>
#include <climits>
#include <cstdint>
#include <cstring>

using namespace LAMMPS_NS;
using namespace FixConst;
using PyroSPH::Sphere;
namespace hs = PyroSPH::hs;

static constexpr int COMM_STATE = 15, COMM_ONE = 1;
enum { CF_STATE, CF_MATCHED, CF_BEST };

FixRotSPHMerge::FixRotSPHMerge(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  vector_flag = 1;
  size_vector = 10;
  extvector = 0;
  global_freq = 1;
  force_reneighbor = 1;
  next_reneighbor = -1;
  comm_forward = COMM_STATE;

  auto value = [&](int &i, const char *key) -> const char * {
    if (i + 1 >= narg) error->all(FLERR, "fix rotsph/merge: keyword '{}' is missing its value", key);
    return arg[++i];
  };
  auto number = [&](int &i, const char *key) {
    const char *v = value(i, key);
    if (!utils::is_double(v)) error->all(FLERR, "fix rotsph/merge: '{}' needs a number, got '{}'", key, v);
    const double x = std::strtod(v, nullptr);
    if (!std::isfinite(x)) error->all(FLERR, "fix rotsph/merge: '{}' must be finite, got '{}'", key, v);
    return x;
  };
  auto count = [&](int &i, const char *key, const char *what) {    // an integer >= 1
    const char *v = value(i, key);
    if (!utils::is_integer(v) || std::atoi(v) < 1)
      error->all(FLERR, "fix rotsph/merge: '{}' must be an integer >= 1{}, got '{}'", key, what, v);
    return std::atoi(v);
  };
  auto unit_interval = [&](int &i, const char *key) {
    const double x = number(i, key);
    if (x < 0.0 || x > 1.0)
      error->all(FLERR, "fix rotsph/merge: {} restitution must be in [0, 1], got {}", key, x);
    return x;
  };
  for (int i = 3; i < narg; i++) {
    const std::string k = arg[i];
    if (k == "G") {
      G = number(i, "G");
      if (!(G > 0.0)) error->all(FLERR, "fix rotsph/merge: G must be > 0, got {}", G);
    } else if (k == "fv") {
      fv = number(i, "fv");
      if (!(fv >= 0.0)) error->all(FLERR, "fix rotsph/merge: fv (velocity merge factor) must be >= 0, got {}", fv);
    } else if (k == "fw") {
      fw = number(i, "fw");
      if (!(fw >= 0.0)) error->all(FLERR, "fix rotsph/merge: fw (spin merge factor) must be >= 0, got {}", fw);
    } else if (k == "normal") {
      en = unit_interval(i, "normal");
    } else if (k == "tangential") {
      et = unit_interval(i, "tangential");
    } else if (k == "overlap") {
      const std::string v = value(i, "overlap");
      if (v == "pass") overlap = PASS;
      else if (v == "glue") overlap = GLUE;
      else if (v == "merge") overlap = MERGE;
      else if (v == "repel") overlap = REPEL;
      else error->all(FLERR, "fix rotsph/merge: unknown overlap mode '{}' (pass, glue, merge, repel)", v);
    } else if (k == "search") {
      const std::string v = value(i, "search");
      if (v == "list") search = LIST;
      else if (v == "swept") search = SWEPT;
      else error->all(FLERR, "fix rotsph/merge: unknown search '{}' (list, swept)", v);
    } else if (k == "absorbed") {
      // the absorbed-mass counter continues from this value (a resumed run adds to it in the
      // same order as the uninterrupted one)
      m_absorbed = number(i, "absorbed");
      if (!(m_absorbed >= 0.0)) error->all(FLERR, "fix rotsph/merge: 'absorbed' must be a mass >= 0 kg, got {}", m_absorbed);
    } else if (k == "dead") {
      dead_name = value(i, "dead");
    } else if (k == "rounds") {
      maxrounds = count(i, "rounds", "");
    } else if (k == "bounce") {
      const std::string v = value(i, "bounce");
      if (v == "yes") bounce = true;
      else if (v == "no") bounce = false;
      else error->all(FLERR, "fix rotsph/merge: 'bounce' must be yes or no, got '{}'", v);
    } else if (k == "cascade") {
      cascade = count(i, "cascade", " (passes per step)");
    } else if (k == "allowed_overlap") {
      const double a = number(i, "allowed_overlap");
      if (!(a >= 0.0 && a < 1.0))
        error->all(FLERR, "fix rotsph/merge: allowed_overlap (relative overlap of a contact) must be in [0, 1), got {}", a);
      allowed2 = a * a;
    } else if (k == "outgrow") {
      const std::string v = value(i, "outgrow");
      if (v == "stop") outgrow_stop = true;
      else if (v == "warn") outgrow_stop = false;
      else error->all(FLERR, "fix rotsph/merge: unknown outgrow action '{}' (stop, warn)", v);
    } else
      error->all(FLERR, "fix rotsph/merge: unknown keyword '{}' (G, fv, fw, normal, tangential, overlap, search, absorbed, dead, rounds, cascade, allowed_overlap, outgrow, bounce)", k);
  }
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

// The event of a pair (A = lower ID) in the next step: K_MERGE or K_BOUNCE for a collision (a pair
// that touches within dt, or overlaps now, approaches and was apart one step ago), the overlap
// mode's event for a pair that already overlapped, or -1 (nothing; pass = an overlap let through).
// Overlap 'pass' is the method's rule (OpenSPH core/gravity/Collision.h, MergeBoundHandler): an
// overlapping pair merges only if it is slower than the mutual escape speed (f_v) AND the merger
// spins sub-critically (f_w); otherwise it is not an overlap and the spheres pass through each
// other. 'glue' merges on the spin test alone (any relative speed).
int FixRotSPHMerge::classify(const Sphere &A, const Sphere &B, double dt, double &tau, bool &pass) const
{
  pass = false;
  tau = 0.0;
  double dx[3], dv[3];
  for (int k = 0; k < 3; k++) {
    dx[k] = B.x[k] - A.x[k];
    dv[k] = B.v[k] - A.v[k];
  }
  const double R = A.r + B.r, d2 = hs::dot(dx, dx);
  auto collide = [&]() {
    return (hs::bound(A, B, G, fv) && hs::subcritical(hs::merger(A, B), G, fw)) ? K_MERGE : K_BOUNCE;
  };
  if (d2 < R * R) {
    const double b = hs::dot(dx, dv);
    // a relative overlap within the allowed one (OpenSPH collision.allowed_overlap): touching,
    // a collision if approaching (e.g. a pair brought together again after a bounce), else nothing.
    // Geometric, so the classification does not depend on the step
    if (1.0 - d2 / (R * R) <= allowed2) return b < 0.0 ? collide() : -1;
    double xp[3];
    for (int k = 0; k < 3; k++) xp[k] = dx[k] - dv[k] * dt;
    if (b < 0.0 && hs::dot(xp, xp) >= R * R) return collide();    // a contact caught late
    switch (overlap) {
      case MERGE: return K_OVMERGE;
      case REPEL: return d2 > 0.0 ? K_REPEL : -1;
      case GLUE:
        if (hs::subcritical(hs::merger(A, B), G, fw)) return K_OVMERGE;
        pass = true;
        return -1;
      default:
        if (hs::bound(A, B, G, fv) && hs::subcritical(hs::merger(A, B), G, fw)) return K_OVMERGE;
        pass = true;
        return -1;
    }
  }
  const double t = hs::contact_time(dx, dv, R);
  if (t < 0.0 || t > dt) return -1;
  tau = t;
  return collide();
}

// Candidate events of the pairs in the list (each local-ghost pair is seen by both owners).
void FixRotSPHMerge::find_candidates()
{
  cand.clear();
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  const tagint *tag = atom->tag;
  const double dt = update->dt;
  const int inum = list->inum;
  const int *ilist = list->ilist, *numneigh = list->numneigh;
  int **firstneigh = list->firstneigh;
  bigint npass = 0;
  for (int ii = 0; ii < inum; ii++) {
    const int i0 = ilist[ii];
    if (!(mask[i0] & groupbit)) continue;
    const int *jlist = firstneigh[i0];
    for (int jj = 0; jj < numneigh[i0]; jj++) {
      const int j0 = jlist[jj] & NEIGHMASK;
      if (!(mask[j0] & groupbit) || tag[j0] == tag[i0]) continue;
      const int i = tag[i0] < tag[j0] ? i0 : j0, j = i == i0 ? j0 : i0;    // i: lower ID
      const Sphere A = load(i), B = load(j);
      Cand c{i, j, 0.0, tag[i], tag[j], -1};
      bool pass = false;
      c.kind = classify(A, B, dt, c.tau, pass);
      if (pass && i < nlocal) npass++;
      if (c.kind >= 0) cand.push_back(c);
    }
  }
  n_pass_step = npass;
}

// Deterministic matching: rounds of mutually preferred partners among unmatched spheres.
void FixRotSPHMerge::match()
{
  const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
  const tagint *tag = atom->tag;
  for (int i = 0; i < nall; i++) matched[i] = 0;
  const int nc = (int) cand.size();
  accepted.assign(nc, 0);
  std::vector<int> pick(nlocal);
  auto less = [&](const Cand &a, const Cand &b) {
    if (a.tau != b.tau) return a.tau < b.tau;
    if (a.ta != b.ta) return a.ta < b.ta;
    return a.tb < b.tb;
  };
  for (int round = 0; round < maxrounds; round++) {
    if (round > 0) {
      commflag = CF_MATCHED;
      comm->forward_comm(this, COMM_ONE);
    }
    std::fill(pick.begin(), pick.end(), -1);
    for (int c = 0; c < nc; c++) {
      const Cand &q = cand[c];
      if (accepted[c] || matched[q.i] || matched[q.j]) continue;
      for (const int e : {q.i, q.j})
        if (e < nlocal && (pick[e] < 0 || less(q, cand[pick[e]]))) pick[e] = c;
    }
    for (int i = 0; i < nlocal; i++) {
      if (pick[i] < 0) best[i] = 0.0;
      else {
        const Cand &q = cand[pick[i]];
        best[i] = (double) (q.i == i ? q.tb : q.ta);
      }
    }
    commflag = CF_BEST;
    comm->forward_comm(this, COMM_ONE);
    int nacc = 0;
    for (int c = 0; c < nc; c++) {
      const Cand &q = cand[c];
      if (accepted[c] || matched[q.i] || matched[q.j]) continue;
      if (best[q.i] == (double) tag[q.j] && best[q.j] == (double) tag[q.i]) {
        accepted[c] = 1;
        matched[q.i] = matched[q.j] = 1;
        nacc++;
      }
    }
    int nacc_all = 0;
    MPI_Allreduce(&nacc, &nacc_all, 1, MPI_INT, MPI_SUM, world);
    if (nacc_all == 0) break;
  }
}

// Carry out the accepted events; each rank writes only its own atoms.
void FixRotSPHMerge::apply()
{
  const int nlocal = atom->nlocal;
  double **x = atom->x, **v = atom->v, **omega = atom->omega, **f = atom->f, **torque = atom->torque;
  double *rmass = atom->rmass, *radius = atom->radius;
  int *mask = atom->mask;
  auto store = [&](int i, const Sphere &s) {
    for (int k = 0; k < 3; k++) {
      x[i][k] = s.x[k];
      v[i][k] = s.v[k];
      omega[i][k] = s.w[k];
    }
    rmass[i] = s.m;
    radius[i] = s.r;
  };
  bigint dm = 0, dov = 0, db = 0, dr = 0, dd = 0;
  double dmass = 0.0;
  for (int c = 0; c < (int) cand.size(); c++) {
    const Cand &q = cand[c];
    const int i = q.i, j = q.j;
    if (!accepted[c]) {
      if (i < nlocal) dd++;
      continue;
    }
    Sphere A = load(i), B = load(j);
    if (q.kind == K_MERGE || q.kind == K_OVMERGE) {
      const Sphere C = hs::merger(A, B);
      if (i < nlocal) {
        // the survivor carries the absorbed sphere's force and torque into the next half-kick
        // plus the torque about the merger of the forces that acted on the two parts, so that
        // the next half-kick changes the total angular momentum exactly as it would have
        const double *fj = j < nlocal ? f[j] : ft[j];
        const double *tj = j < nlocal ? torque[j] : ft[j] + 3;
        double fs[6], ra[3], rb[3], ta[3], tb[3];
        for (int k = 0; k < 3; k++) {
          ra[k] = A.x[k] - C.x[k];
          rb[k] = B.x[k] - C.x[k];
        }
        hs::cross(ra, f[i], ta);
        hs::cross(rb, fj, tb);
        for (int k = 0; k < 3; k++) {
          fs[k] = f[i][k] + fj[k];
          fs[3 + k] = torque[i][k] + tj[k] + ta[k] + tb[k];
        }
        store(i, C);
        for (int k = 0; k < 3; k++) {
          f[i][k] = fs[k];
          torque[i][k] = fs[3 + k];
        }
        dm++;
        if (q.kind == K_OVMERGE) dov++;
        dmass += B.m;
      }
      if (j < nlocal) {
        // neutralised: out of every group but 'all' and the dead group, at rest, no force
        mask[j] = (mask[j] & group->bitmask[0]) | deadbit;
        for (int k = 0; k < 3; k++) v[j][k] = omega[j][k] = f[j][k] = torque[j][k] = 0.0;
      }
    } else if (q.kind == K_BOUNCE) {
      // drift both to the contact, bounce there, drift back with the new velocities: the
      // positions at the end of the next step are those of the exact ballistic bounce, and
      // momentum and angular momentum are conserved (the impulse acts on the line of centres)
      const double tau = q.tau;
      hs::bounce_at_contact(A, B, tau, en, et);
      // the next half-kick uses this step's forces at the moved positions: a torque
      // (x_old - x_new) x f keeps its change of the total angular momentum as it was
      auto kick_torque = [&](int a, const Sphere &s) {
        double dxo[3], t[3];
        for (int k = 0; k < 3; k++) dxo[k] = x[a][k] - s.x[k];
        hs::cross(dxo, f[a], t);
        for (int k = 0; k < 3; k++) torque[a][k] += t[k];
      };
      if (i < nlocal) {
        kick_torque(i, A);
        store(i, A);
        db++;
      }
      if (j < nlocal) {
        kick_torque(j, B);
        store(j, B);
      }
    } else if (q.kind == K_REPEL) {
      double n[3] = {B.x[0] - A.x[0], B.x[1] - A.x[1], B.x[2] - A.x[2]};
      const double d = std::sqrt(hs::dot(n, n));
      for (int k = 0; k < 3; k++) n[k] /= d;
      hs::repel(A, B, n, A.r + B.r - d);
      if (i < nlocal) {
        store(i, A);
        dr++;
      }
      if (j < nlocal) store(j, B);
    }
  }
  step_counts[0] = (double) dm;
  step_counts[1] = (double) db;
  step_counts[2] = (double) dov;
  step_counts[3] = (double) dr;
  step_counts[4] = (double) dd;
  step_counts[5] = dmass;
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
    for (int a = 0; a < n; a++) {
      const int i = list_[a];
      for (int k = 0; k < 3; k++) buf[m++] = v[i][k];
      for (int k = 0; k < 3; k++) buf[m++] = omega[i][k];
      for (int k = 0; k < 3; k++) buf[m++] = f[i][k];
      for (int k = 0; k < 3; k++) buf[m++] = torque[i][k];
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

// ---------------------------------------------------------------------------------------------
// search swept

// Every rank gets all live spheres of the group, sorted by atom ID (the same array everywhere).
void FixRotSPHMerge::gather_live()
{
  constexpr int W = 18;    // tag x v omega f torque m r
  const int nlocal = atom->nlocal;
  const int *mask = atom->mask;
  double **x = atom->x, **v = atom->v, **w = atom->omega, **f = atom->f, **t = atom->torque;
  gsend.clear();
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    gsend.push_back((double) atom->tag[i]);
    for (double **a : {x, v, w, f, t})
      for (int k = 0; k < 3; k++) gsend.push_back(a[i][k]);
    gsend.push_back(atom->rmass[i]);
    gsend.push_back(atom->radius[i]);
  }
  const int nprocs = comm->nprocs;
  gcounts.resize(nprocs);
  gdispls.resize(nprocs);
  int nw = (int) gsend.size();
  MPI_Allgather(&nw, 1, MPI_INT, gcounts.data(), 1, MPI_INT, world);
  long long total = 0;
  for (int p = 0; p < nprocs; p++) {
    gdispls[p] = (int) total;
    total += gcounts[p];
  }
  if (total > (long long) INT_MAX) error->all(FLERR, "fix rotsph/merge: too many spheres ({}) to gather", total / W);
  grecv.resize((size_t) total);
  MPI_Allgatherv(gsend.data(), nw, MPI_DOUBLE, grecv.data(), gcounts.data(), gdispls.data(), MPI_DOUBLE, world);
  const int n = (int) (total / W);
  gs.resize(n);
  for (int j = 0; j < n; j++) {
    const double *b = &grecv[(size_t) W * j];
    GSphere &g = gs[j];
    g.tag = (tagint) b[0];
    for (int k = 0; k < 3; k++) {
      g.x[k] = b[1 + k];
      g.v[k] = b[4 + k];
      g.w[k] = b[7 + k];
      g.f[k] = b[10 + k];
      g.t[k] = b[13 + k];
    }
    g.m = b[16];
    g.r = b[17];
    g.tev = -1.0;
    g.virt = false;
    g.partner = 0;
  }
  std::sort(gs.begin(), gs.end(), [](const GSphere &a, const GSphere &b) { return a.tag < b.tag; });
}

// Pairs whose swept volumes (a sphere moving on a straight line over the step) may meet. Each
// path is cut into segments no longer than half a cell; a segment's box (+ radius) goes into
// every cell of a uniform grid (cell = 4 median radii) that it touches, and boxes sharing a cell
// are tested (each pair of boxes once: in the cell of the low corner of their intersection).
// The cost follows the number of spheres and the length of their own paths, not the fastest
// sphere's. Boxes that would cover too many cells (a body far larger than the rest) are tested
// against all boxes directly.
void FixRotSPHMerge::swept_pairs()
{
  gpairs.clear();
  const int n = (int) gs.size();
  search_pairs = search_prims = 0.0;
  if (n < 2) return;
  const double dt = update->dt;
  std::vector<double> rr(n);
  for (int j = 0; j < n; j++) rr[j] = gs[j].r;
  std::nth_element(rr.begin(), rr.begin() + n / 2, rr.end());
  double c = 4.0 * rr[n / 2];
  const double seg = 0.5 * c;
  struct Box {
    double lo[3], hi[3];
    int s;
  };
  std::vector<Box> box;
  box.reserve(n);
  double glo[3] = {INFINITY, INFINITY, INFINITY}, ghi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (int j = 0; j < n; j++) {
    const GSphere &g = gs[j];
    const double L = std::sqrt(hs::dot(g.v, g.v)) * dt;
    const int ns = L > seg ? (int) std::min(std::ceil(L / seg), 100000.0) : 1;
    for (int q = 0; q < ns; q++) {
      const double t0 = dt * q / ns, t1 = dt * (q + 1) / ns;
      Box b;
      b.s = j;
      for (int k = 0; k < 3; k++) {
        const double a0 = g.x[k] + g.v[k] * t0, a1 = g.x[k] + g.v[k] * t1;
        b.lo[k] = std::fmin(a0, a1) - g.r;
        b.hi[k] = std::fmax(a0, a1) + g.r;
        glo[k] = std::fmin(glo[k], b.lo[k]);
        ghi[k] = std::fmax(ghi[k], b.hi[k]);
      }
      box.push_back(b);
    }
  }
  const int nb = (int) box.size();
  search_prims = nb;
  for (int k = 0; k < 3; k++) c = std::fmax(c, (ghi[k] - glo[k]) / 1.0e6);    // keys fit in 21 bits
  auto cell = [&](double y, int k) { return (long long) std::floor((y - glo[k]) / c); };
  auto overlap = [&](const Box &a, const Box &b) {
    for (int k = 0; k < 3; k++)
      if (a.lo[k] > b.hi[k] || b.lo[k] > a.hi[k]) return false;
    return true;
  };
  constexpr long long MAXCELLS = 4096;
  std::vector<std::pair<uint64_t, int>> ent;
  ent.reserve(4 * (size_t) nb);
  std::vector<int> huge;
  for (int b = 0; b < nb; b++) {
    long long lo[3], hi[3], nc = 1;
    for (int k = 0; k < 3; k++) {
      lo[k] = cell(box[b].lo[k], k);
      hi[k] = cell(box[b].hi[k], k);
      nc *= hi[k] - lo[k] + 1;
    }
    if (nc > MAXCELLS) {
      huge.push_back(b);
      continue;
    }
    for (long long ix = lo[0]; ix <= hi[0]; ix++)
      for (long long iy = lo[1]; iy <= hi[1]; iy++)
        for (long long iz = lo[2]; iz <= hi[2]; iz++)
          ent.emplace_back((uint64_t) ix | ((uint64_t) iy << 21) | ((uint64_t) iz << 42), b);
  }
  std::sort(ent.begin(), ent.end());
  std::vector<std::pair<int, int>> &out = gpairs;
  double tested = 0.0;
  auto add = [&](int a, int b) {
    const int sa = box[a].s, sb = box[b].s;
    if (sa != sb) out.emplace_back(std::min(sa, sb), std::max(sa, sb));
  };
  const size_t ne = ent.size();
  for (size_t e0 = 0; e0 < ne;) {
    size_t e1 = e0;
    while (e1 < ne && ent[e1].first == ent[e0].first) e1++;
    const uint64_t key = ent[e0].first;
    const long long kc[3] = {(long long) (key & 0x1FFFFF), (long long) ((key >> 21) & 0x1FFFFF),
                             (long long) (key >> 42)};
    for (size_t p = e0; p < e1; p++)
      for (size_t q = p + 1; q < e1; q++) {
        const Box &A = box[ent[p].second], &B = box[ent[q].second];
        if (A.s == B.s) continue;
        tested += 1.0;
        if (!overlap(A, B)) continue;
        // report once: in the cell of the low corner of the intersection
        bool here = true;
        for (int k = 0; k < 3 && here; k++) here = cell(std::fmax(A.lo[k], B.lo[k]), k) == kc[k];
        if (here) add(ent[p].second, ent[q].second);
      }
    e0 = e1;
  }
  for (size_t h = 0; h < huge.size(); h++) {
    const int a = huge[h];
    for (int b = 0; b < nb; b++) {
      if (b == a || box[b].s == box[a].s) continue;
      // huge-huge pairs once (from the lower index)
      if (std::binary_search(huge.begin(), huge.end(), b) && b < a) continue;
      tested += 1.0;
      if (overlap(box[a], box[b])) add(a, b);
    }
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  search_pairs = tested;
}

// The step's events in passes. Pass 0: every candidate pair of the step (collisions within the
// step, overlaps), each sphere in at most one event (the matching). With 'cascade N' > 1 (overlap
// pass or glue) the events then continue within the same step, as in OpenSPH's
// HardSphereSolver::collide (an event queue in which the spheres of an event are searched again
// for later events in the step, up to collision.max_bounces = 100 per particle and step): passes
// 1.. search the pairs again with the current state (mergers, and bounced spheres with their new
// velocities from the drift-back start position of the bounce) and handle the events one after
// the other in the order of their contact times, each tested again (escape speed, spin) on the
// current state of both: overlap merges (not with a sphere that bounced this step, whose start
// position is virtual), and collisions later in the step than both spheres' previous events (not
// the pair that has just bounced off each other). Until a pass does nothing or N passes are done.
// So the merging of a hand-off's overlapping spheres completes within a step, and a large body
// hit by many spheres in one step takes all of them, whatever the step; with one event per
// sphere per step (cascade 1, the former behaviour) the early reaccumulation followed the number
// of steps, and deferred collisions turned into pass-throughs, so M_LR depended on the step.
void FixRotSPHMerge::swept_step()
{
  gather_live();
  std::vector<char> out;    // absorbed or repelled this step: not in later passes
  for (int pass = 0; pass < cascade; pass++) {
    if (pass > 0) {
      size_t k = 0;
      for (size_t a = 0; a < gs.size(); a++)
        if (!out[a]) gs[k++] = gs[a];
      gs.resize(k);
    }
    if (!swept_pass(pass, out)) break;
    if (overlap != PASS && overlap != GLUE) break;    // merge/repel: every overlap resolved in pass 0
    if (!bounce) break;    // bounce no (granular): its memory of contacts is per step, one pass
  }
  // no forced rebuild: the fix uses no neighbour list, and a survivor moved to the centre of mass
  // migrates at the next rebuild that LAMMPS's displacement check triggers
}

// One pass over the gathered spheres; true if a later pass may find more overlap merges.
bool FixRotSPHMerge::swept_pass(int pass, std::vector<char> &out)
{
  swept_pairs();
  const int n = (int) gs.size();
  const double dt = update->dt;
  out.assign(n, 0);
  auto sph = [&](int a) {
    Sphere s;
    const GSphere &g = gs[a];
    for (int k = 0; k < 3; k++) {
      s.x[k] = g.x[k];
      s.v[k] = g.v[k];
      s.w[k] = g.w[k];
    }
    s.m = g.m;
    s.r = g.r;
    return s;
  };
  cand.clear();
  bigint npass = 0;
  std::set<std::pair<tagint, tagint>> still;    // bounce no: the remembered contacts that go on
  // bounce no: the merger of gs[a], gs[b] shrunk, if needed, to the largest radius that overlaps no
  // third live sphere (a soft contact would turn a merger's new overlaps into an explosion); mass,
  // momentum and angular momentum are kept (I w unchanged: the spin grows as 1 / r^2)
  auto fitted = [&](int a, int b, const Sphere &A, const Sphere &B) {
    Sphere C = hs::merger(A, B);
    double rf = C.r;
    for (int k = 0; k < n; k++) {
      if (k == a || k == b) continue;
      const double d[3] = {gs[k].x[0] - C.x[0], gs[k].x[1] - C.x[1], gs[k].x[2] - C.x[2]};
      rf = std::fmin(rf, std::sqrt(hs::dot(d, d)) - gs[k].r);
    }
    if (rf < C.r) {
      const double q = C.r / rf;
      for (int k = 0; k < 3; k++) C.w[k] *= q * q;
      C.r = rf;
    }
    return C;
  };
  auto fits = [&](int a, int b, const Sphere &A, const Sphere &B) {
    const Sphere C = fitted(a, b, A, B);
    return C.r >= std::fmax(A.r, B.r) && hs::subcritical(C, G, fw);
  };
  for (const auto &pr : gpairs) {
    Cand c{pr.first, pr.second, 0.0, gs[pr.first].tag, gs[pr.second].tag, -1};
    const Sphere A = sph(pr.first), B = sph(pr.second);
    if (!bounce) {
      const double dx[3] = {B.x[0] - A.x[0], B.x[1] - A.x[1], B.x[2] - A.x[2]};
      if (hs::dot(dx, dx) < (A.r + B.r) * (A.r + B.r) && contacts.count({c.ta, c.tb})) {
        still.insert({c.ta, c.tb});    // a contact that failed the tests at its start
        continue;
      }
    }
    bool through = false;
    c.kind = classify(A, B, dt, c.tau, through);
    if (through && pass == 0) npass++;
    // bounce no: a pair that fails the tests, or whose fitted merger would be smaller than its
    // larger part or spin super-critically, is a contact left to the pair force
    if (!bounce && (c.kind == K_BOUNCE ||
                    ((c.kind == K_MERGE || c.kind == K_OVMERGE) && !fits(pr.first, pr.second, A, B)))) {
      still.insert({c.ta, c.tb});
      c.kind = -1;
    }
    if (c.kind >= 0 && (pass == 0 || c.kind == K_OVMERGE || c.kind == K_MERGE || c.kind == K_BOUNCE))
      cand.push_back(c);
  }
  if (!bounce) contacts.swap(still);
  n_pass += npass;
  double r = 0.0;
  for (const GSphere &g : gs) r = std::fmax(r, g.r);
  if (pass == 0) rmax_live = r;
  const int nc = (int) cand.size();
  if (nc == 0) return false;
  if (pass > 0)    // one after the other, in the order of their contact times (overlaps: 0)
    std::sort(cand.begin(), cand.end(), [](const Cand &a, const Cand &b) {
      if (a.tau != b.tau) return a.tau < b.tau;
      if (a.ta != b.ta) return a.ta < b.ta;
      return a.tb < b.tb;
    });

  // pass 0: the same matching as with the list, done on the whole set by every rank; later
  // passes: every candidate in turn, tested again below
  std::vector<int> mt(n, 0), pick(n);
  accepted.assign(nc, pass > 0 ? 1 : 0);
  auto less = [&](const Cand &a, const Cand &b) {
    if (a.tau != b.tau) return a.tau < b.tau;
    if (a.ta != b.ta) return a.ta < b.ta;
    return a.tb < b.tb;
  };
  for (int round = 0; round < (pass > 0 ? 0 : maxrounds); round++) {
    std::fill(pick.begin(), pick.end(), -1);
    for (int q = 0; q < nc; q++) {
      const Cand &c = cand[q];
      if (accepted[q] || mt[c.i] || mt[c.j]) continue;
      for (const int e : {c.i, c.j})
        if (pick[e] < 0 || less(c, cand[pick[e]])) pick[e] = q;
    }
    int nacc = 0;
    for (int q = 0; q < nc; q++) {
      const Cand &c = cand[q];
      if (accepted[q] || mt[c.i] || mt[c.j]) continue;
      if (pick[c.i] == q && pick[c.j] == q) {
        accepted[q] = 1;
        mt[c.i] = mt[c.j] = 1;
        nacc++;
      }
    }
    if (nacc == 0) break;
  }

  const int nlocal = atom->nlocal;
  double **x = atom->x, **v = atom->v, **omega = atom->omega, **f = atom->f, **torque = atom->torque;
  double *rmass = atom->rmass, *radius = atom->radius;
  int *mask = atom->mask;
  auto own = [&](tagint t) {
    const int i = atom->map(t);
    return (i >= 0 && i < nlocal) ? i : -1;
  };
  auto store = [&](int i, const Sphere &s) {
    for (int k = 0; k < 3; k++) {
      x[i][k] = s.x[k];
      v[i][k] = s.v[k];
      omega[i][k] = s.w[k];
    }
    rmass[i] = s.m;
    radius[i] = s.r;
  };
  bool merged = false, waiting = false, bounced = false;
  // whether swept_step() runs another pass after this one (see there)
  const bool more = pass + 1 < cascade && (overlap == PASS || overlap == GLUE) && bounce;
  for (int q = 0; q < nc; q++) {
    const Cand &c = cand[q];
    if (!accepted[q]) {
      // an event not matched in pass 0 goes on to the next pass (else to the next step)
      if (more) waiting = true;
      else n_defer++;
      continue;
    }
    double tau = c.tau;
    int kind = c.kind;
    if (pass > 0) {
      // one after the other: a sphere may have merged (or been absorbed) earlier in this pass
      bool through;
      if (out[c.i] || out[c.j]) continue;
      kind = classify(sph(c.i), sph(c.j), dt, tau, through);
      const GSphere &a = gs[c.i], &b = gs[c.j];
      if (kind == K_OVMERGE) {
        // a sphere that bounced this step sits at a virtual start position: no overlaps with it
        if (a.virt || b.virt) continue;
      } else if (kind == K_MERGE || kind == K_BOUNCE) {
        // a later event of both spheres, not the pair that has just bounced off each other
        if (!(tau > std::fmax(a.tev, b.tev)) || (a.partner == b.tag && b.partner == a.tag)) continue;
      } else
        continue;
    }
    Sphere A = sph(c.i), B = sph(c.j);
    GSphere &ga = gs[c.i], &gb = gs[c.j];
    const int il = own(c.ta), jl = own(c.tb);
    if (kind == K_MERGE || kind == K_OVMERGE) {
      const Sphere C = bounce ? hs::merger(A, B) : fitted(c.i, c.j, A, B);
      n_merge++;
      if (kind == K_OVMERGE) n_ovmerge++;
      m_absorbed += B.m;
      merged = true;
      // the survivor carries both forces, and their torque about the merger (see apply())
      double ra[3], rb[3], ta[3], tb[3];
      for (int k = 0; k < 3; k++) {
        ra[k] = A.x[k] - C.x[k];
        rb[k] = B.x[k] - C.x[k];
      }
      hs::cross(ra, ga.f, ta);
      hs::cross(rb, gb.f, tb);
      // the survivor's state, kept for the next pass (every rank keeps the same copy)
      for (int k = 0; k < 3; k++) {
        ga.x[k] = C.x[k];
        ga.v[k] = C.v[k];
        ga.w[k] = C.w[k];
        ga.f[k] = ga.f[k] + gb.f[k];
        ga.t[k] = ga.t[k] + gb.t[k] + ta[k] + tb[k];
      }
      ga.m = C.m;
      ga.r = C.r;
      // the merger exists from the event on; its start position is virtual if a part's was
      ga.tev = std::fmax(std::fmax(ga.tev, gb.tev), kind == K_MERGE ? tau : 0.0);
      ga.virt = ga.virt || gb.virt;
      ga.partner = 0;
      out[c.j] = 1;
      if (il >= 0) {
        store(il, C);
        for (int k = 0; k < 3; k++) {
          f[il][k] = ga.f[k];
          torque[il][k] = ga.t[k];
        }
      }
      if (jl >= 0) {
        mask[jl] = (mask[jl] & group->bitmask[0]) | deadbit;
        for (int k = 0; k < 3; k++) v[jl][k] = omega[jl][k] = f[jl][k] = torque[jl][k] = 0.0;
      }
      if (!bounce) {    // the merger's contacts are new; rebuild the lists (a pair force must drop the absorbed sphere)
        for (auto it = contacts.begin(); it != contacts.end();)
          it = (it->first == c.ta || it->second == c.ta || it->first == c.tb || it->second == c.tb)
              ? contacts.erase(it) : std::next(it);
        next_reneighbor = update->ntimestep + 1;
      }
    } else if (kind == K_BOUNCE) {
      n_bounce++;
      hs::bounce_at_contact(A, B, tau, en, et);
      // the gathered copy follows the bounce (a later pass may take the sphere again); the next
      // half-kick uses this step's force at the moved position, so a torque (x_old - x_new) x f
      // keeps its change of the total angular momentum
      auto moved = [&](int a, GSphere &g, const Sphere &s, tagint other) {
        double dxo[3], t[3];
        for (int k = 0; k < 3; k++) dxo[k] = g.x[k] - s.x[k];
        hs::cross(dxo, g.f, t);
        for (int k = 0; k < 3; k++) {
          g.t[k] += t[k];
          g.x[k] = s.x[k];
          g.v[k] = s.v[k];
          g.w[k] = s.w[k];
        }
        g.tev = tau;
        g.virt = true;
        g.partner = other;
        if (a >= 0) {
          store(a, s);
          for (int k = 0; k < 3; k++) torque[a][k] = g.t[k];
        }
      };
      moved(il, ga, A, c.tb);
      moved(jl, gb, B, c.ta);
      bounced = true;
    } else if (kind == K_REPEL) {
      n_repel++;
      double nrm[3] = {B.x[0] - A.x[0], B.x[1] - A.x[1], B.x[2] - A.x[2]};
      const double d = std::sqrt(hs::dot(nrm, nrm));
      for (int k = 0; k < 3; k++) nrm[k] /= d;
      hs::repel(A, B, nrm, A.r + B.r - d);
      if (il >= 0) store(il, A);
      if (jl >= 0) store(jl, B);
      out[c.i] = out[c.j] = 1;
    }
  }
  return merged || waiting || bounced;
}
