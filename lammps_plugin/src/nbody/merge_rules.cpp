// pyrotsph: fix rotsph/merge — the rules: what a pair does in the next step (classify: merge,
// bounce, pass, overlap merge or repel; the physics is in hard_sphere.h), and the application of
// the accepted events of the list search (apply: apply_merge, apply_bounce at the contact,
// apply_repel; each rank writes only its own atoms). The swept search applies its events in
// swept_events (merge_events.cpp). See fix_rotsph_merge.cpp and docs/fix_rotsph_merge.md.
#include "fix_rotsph_merge.h"

#include "atom.h"
#include "group.h"

#include <cmath>

using namespace LAMMPS_NS;
using namespace FixConst;
using PyroSPH::Sphere;
namespace hs = PyroSPH::hs;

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

// Carry out the accepted events; each rank writes only its own atoms.
void FixRotSPHMerge::apply()
{
  const int nlocal = atom->nlocal;
  bigint dm = 0, dov = 0, db = 0, dr = 0, dd = 0;
  double dmass = 0.0;
  for (int c = 0; c < (int) cand.size(); c++) {
    const Cand &q = cand[c];
    if (!accepted[c]) {
      if (q.i < nlocal) dd++;
      continue;
    }
    if (q.kind == K_MERGE || q.kind == K_OVMERGE) apply_merge(q, dm, dov, dmass);
    else if (q.kind == K_BOUNCE) apply_bounce(q, db);
    else if (q.kind == K_REPEL) apply_repel(q, dr);
  }
  step_counts[0] = (double) dm;
  step_counts[1] = (double) db;
  step_counts[2] = (double) dov;
  step_counts[3] = (double) dr;
  step_counts[4] = (double) dd;
  step_counts[5] = dmass;
}

// A merger: the survivor (i, the lower ID) takes the merged state, j is absorbed. The owner of i
// counts it (dm, dov for an overlap, dmass the absorbed mass).
void FixRotSPHMerge::apply_merge(const Cand &q, bigint &dm, bigint &dov, double &dmass)
{
  const int nlocal = atom->nlocal, i = q.i, j = q.j;
  double **v = atom->v, **omega = atom->omega, **f = atom->f, **torque = atom->torque;
  const Sphere A = load(i), B = load(j);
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
    atom->mask[j] = (atom->mask[j] & group->bitmask[0]) | deadbit;
    for (int k = 0; k < 3; k++) v[j][k] = omega[j][k] = f[j][k] = torque[j][k] = 0.0;
  }
}

// A bounce: drift both to the contact, bounce there, drift back with the new velocities: the
// positions at the end of the next step are those of the exact ballistic bounce, and momentum
// and angular momentum are conserved (the impulse acts on the line of centres). The owner of i
// counts it (db).
void FixRotSPHMerge::apply_bounce(const Cand &q, bigint &db)
{
  const int nlocal = atom->nlocal, i = q.i, j = q.j;
  double **x = atom->x, **f = atom->f, **torque = atom->torque;
  Sphere A = load(i), B = load(j);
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
}

// overlap repel: both pushed apart along the line of centres. The owner of i counts it (dr).
void FixRotSPHMerge::apply_repel(const Cand &q, bigint &dr)
{
  const int nlocal = atom->nlocal, i = q.i, j = q.j;
  Sphere A = load(i), B = load(j);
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
