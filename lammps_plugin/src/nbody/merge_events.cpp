// pyrotsph: fix rotsph/merge — the events within a step. search list: the deterministic
// matching (match), every sphere in at most one event per step, the same on any number of ranks.
// search swept: the step's events in passes (swept_step, swept_pass), pass 0 the same matching,
// later passes an event queue in the order of the contact times (OpenSPH's
// HardSphereSolver::collide), each event tested again and carried out on the gathered copy and
// on the atoms this rank owns. A pass: swept_collect (the events), swept_match (which to carry
// out), swept_events (in order: swept_recheck, then swept_merge, swept_bounce or swept_repel). See fix_rotsph_merge.cpp and docs/fix_rotsph_merge.md.
#include "fix_rotsph_merge.h"

#include "atom.h"
#include "comm.h"
#include "group.h"
#include "update.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <set>
#include <utility>
#include <vector>

using namespace LAMMPS_NS;
using namespace FixConst;
using PyroSPH::Sphere;
namespace hs = PyroSPH::hs;

// Deterministic matching: rounds of mutually preferred partners among unmatched spheres.
void FixRotSPHMerge::match()
{
  const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
  const tagint *tag = atom->tag;
  for (int i = 0; i < nall; i++) matched[i] = 0;
  const int nc = (int) cand.size();
  accepted.assign(nc, 0);
  std::vector<int> pick(nlocal);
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
        if (e < nlocal && (pick[e] < 0 || earlier(q, cand[pick[e]]))) pick[e] = c;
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
// Collect the pass's events, put them in order (later passes: the order of their contact times),
// choose the ones to carry out (pass 0: the matching), carry them out.
bool FixRotSPHMerge::swept_pass(int pass, std::vector<char> &out)
{
  swept_pairs();
  out.assign(gs.size(), 0);
  swept_collect(pass);
  double r = 0.0;
  for (const GSphere &g : gs) r = std::fmax(r, g.r);
  if (pass == 0) rmax_live = r;
  if (cand.empty()) return false;
  if (pass > 0)    // one after the other, in the order of their contact times (overlaps: 0)
    std::sort(cand.begin(), cand.end(), [](const Cand &a, const Cand &b) { return earlier(a, b); });
  swept_match(pass);
  return swept_events(pass, out);
}

// The pass's candidate events of the pairs whose paths meet: pass 0 every event, later passes
// the collisions and overlap merges. bounce no: a pair in a remembered contact, or one that fails
// the tests, is a contact left to the pair force (remembered while it overlaps).
void FixRotSPHMerge::swept_collect(int pass)
{
  const double dt = update->dt;
  cand.clear();
  bigint npass = 0;
  std::set<std::pair<tagint, tagint>> still;    // bounce no: the remembered contacts that go on
  for (const auto &pr : gpairs) {
    Cand c{pr.first, pr.second, 0.0, gs[pr.first].tag, gs[pr.second].tag, -1};
    const Sphere A = gsphere(pr.first), B = gsphere(pr.second);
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
                    ((c.kind == K_MERGE || c.kind == K_OVMERGE) && !merger_fits(pr.first, pr.second, A, B)))) {
      still.insert({c.ta, c.tb});
      c.kind = -1;
    }
    if (c.kind >= 0 && (pass == 0 || c.kind == K_OVMERGE || c.kind == K_MERGE || c.kind == K_BOUNCE))
      cand.push_back(c);
  }
  if (!bounce) contacts.swap(still);
  n_pass += npass;
}

// pass 0: the same matching as with the list, done on the whole set by every rank; later
// passes: every candidate in turn, tested again when it is carried out (swept_recheck)
void FixRotSPHMerge::swept_match(int pass)
{
  const int n = (int) gs.size(), nc = (int) cand.size();
  accepted.assign(nc, pass > 0 ? 1 : 0);
  if (pass > 0) return;
  std::vector<int> mt(n, 0), pick(n);
  for (int round = 0; round < maxrounds; round++) {
    std::fill(pick.begin(), pick.end(), -1);
    for (int q = 0; q < nc; q++) {
      const Cand &c = cand[q];
      if (accepted[q] || mt[c.i] || mt[c.j]) continue;
      for (const int e : {c.i, c.j})
        if (pick[e] < 0 || earlier(c, cand[pick[e]])) pick[e] = q;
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
}

// The chosen events in order, each carried out on the gathered copy and on the atoms this rank
// owns; true if a later pass may find more (a merger, a bounce, or an event left waiting).
bool FixRotSPHMerge::swept_events(int pass, std::vector<char> &out)
{
  bool merged = false, waiting = false, bounced = false;
  // whether swept_step() runs another pass after this one (see there)
  const bool more = pass + 1 < cascade && (overlap == PASS || overlap == GLUE) && bounce;
  const int nc = (int) cand.size();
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
    if (pass > 0 && !swept_recheck(c, out, tau, kind)) continue;
    if (kind == K_MERGE || kind == K_OVMERGE) {
      swept_merge(c, kind, tau, out);
      merged = true;
    } else if (kind == K_BOUNCE) {
      swept_bounce(c, tau);
      bounced = true;
    } else if (kind == K_REPEL) {
      swept_repel(c, out);
    }
  }
  return merged || waiting || bounced;
}

// Later passes: the event of c tested again on the current state of both spheres (its kind and
// contact time are updated); false if it no longer happens in this pass.
bool FixRotSPHMerge::swept_recheck(const Cand &c, const std::vector<char> &out, double &tau, int &kind) const
{
  // one after the other: a sphere may have merged (or been absorbed) earlier in this pass
  bool through;
  if (out[c.i] || out[c.j]) return false;
  kind = classify(gsphere(c.i), gsphere(c.j), update->dt, tau, through);
  const GSphere &a = gs[c.i], &b = gs[c.j];
  // a sphere that bounced this step sits at a virtual start position: no overlaps with it
  if (kind == K_OVMERGE) return !(a.virt || b.virt);
  // a later event of both spheres, not the pair that has just bounced off each other
  if (kind == K_MERGE || kind == K_BOUNCE)
    return tau > std::fmax(a.tev, b.tev) && !(a.partner == b.tag && b.partner == a.tag);
  return false;
}

// A merger (collision or overlap): the survivor (lower ID) takes the merged state, the other is
// absorbed; on the gathered copy and on the atoms this rank owns.
void FixRotSPHMerge::swept_merge(const Cand &c, int kind, double tau, std::vector<char> &out)
{
  const Sphere A = gsphere(c.i), B = gsphere(c.j);
  GSphere &ga = gs[c.i], &gb = gs[c.j];
  const int il = owned(c.ta), jl = owned(c.tb);
  const Sphere C = bounce ? hs::merger(A, B) : fitted_merger(c.i, c.j, A, B);
  n_merge++;
  if (kind == K_OVMERGE) n_ovmerge++;
  m_absorbed += B.m;
  // the survivor carries both forces, and their torque about the merger (see apply_merge())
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
  double **f = atom->f, **torque = atom->torque;
  if (il >= 0) {
    store(il, C);
    for (int k = 0; k < 3; k++) {
      f[il][k] = ga.f[k];
      torque[il][k] = ga.t[k];
    }
  }
  if (jl >= 0) {
    double **v = atom->v, **omega = atom->omega;
    atom->mask[jl] = (atom->mask[jl] & group->bitmask[0]) | deadbit;
    for (int k = 0; k < 3; k++) v[jl][k] = omega[jl][k] = f[jl][k] = torque[jl][k] = 0.0;
  }
  if (!bounce) {    // the merger's contacts are new; rebuild the lists (a pair force must drop the absorbed sphere)
    forget_contacts(c.ta, c.tb);
    next_reneighbor = update->ntimestep + 1;
  }
}

// bounce no: the remembered contacts of either sphere are dropped.
void FixRotSPHMerge::forget_contacts(tagint ta, tagint tb)
{
  for (auto it = contacts.begin(); it != contacts.end();)
    it = (it->first == ta || it->second == ta || it->first == tb || it->second == tb)
        ? contacts.erase(it) : std::next(it);
}

// A bounce at the contact time tau: both spheres move to their drift-back start positions with
// the new velocities and spins.
void FixRotSPHMerge::swept_bounce(const Cand &c, double tau)
{
  Sphere A = gsphere(c.i), B = gsphere(c.j);
  const int il = owned(c.ta), jl = owned(c.tb);
  n_bounce++;
  hs::bounce_at_contact(A, B, tau, en, et);
  swept_moved(il, gs[c.i], A, c.tb, tau);
  swept_moved(jl, gs[c.j], B, c.ta, tau);
}

// The gathered copy g follows the bounce to s (a later pass may take the sphere again), and the
// local atom i (-1: not on this rank); the next half-kick uses this step's force at the moved
// position, so a torque (x_old - x_new) x f keeps its change of the total angular momentum.
void FixRotSPHMerge::swept_moved(int i, GSphere &g, const Sphere &s, tagint other, double tau)
{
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
  if (i >= 0) {
    store(i, s);
    for (int k = 0; k < 3; k++) atom->torque[i][k] = g.t[k];
  }
}

// overlap repel: both spheres pushed apart along the line of centres; out of later passes.
void FixRotSPHMerge::swept_repel(const Cand &c, std::vector<char> &out)
{
  Sphere A = gsphere(c.i), B = gsphere(c.j);
  const int il = owned(c.ta), jl = owned(c.tb);
  n_repel++;
  double nrm[3] = {B.x[0] - A.x[0], B.x[1] - A.x[1], B.x[2] - A.x[2]};
  const double d = std::sqrt(hs::dot(nrm, nrm));
  for (int k = 0; k < 3; k++) nrm[k] /= d;
  hs::repel(A, B, nrm, A.r + B.r - d);
  if (il >= 0) store(il, A);
  if (jl >= 0) store(jl, B);
  out[c.i] = out[c.j] = 1;
}

// The gathered sphere gs[a] as a Sphere.
Sphere FixRotSPHMerge::gsphere(int a) const
{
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
}

// The local index of atom ID t if this rank owns it, else -1.
int FixRotSPHMerge::owned(tagint t) const
{
  const int i = atom->map(t);
  return (i >= 0 && i < atom->nlocal) ? i : -1;
}

// bounce no: the merger of gs[a], gs[b] shrunk, if needed, to the largest radius that overlaps no
// third live sphere (a soft contact would turn a merger's new overlaps into an explosion); mass,
// momentum and angular momentum are kept (I w unchanged: the spin grows as 1 / r^2)
Sphere FixRotSPHMerge::fitted_merger(int a, int b, const Sphere &A, const Sphere &B) const
{
  const int n = (int) gs.size();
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
}

// bounce no: whether the fitted merger is at least as large as its larger part and spins
// sub-critically.
bool FixRotSPHMerge::merger_fits(int a, int b, const Sphere &A, const Sphere &B) const
{
  const Sphere C = fitted_merger(a, b, A, B);
  return C.r >= std::fmax(A.r, B.r) && hs::subcritical(C, G, fw);
}
