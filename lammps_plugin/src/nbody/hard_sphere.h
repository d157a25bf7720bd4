// pyrotsph: hard-sphere collision physics of the N-body phase — contact time, merge criteria,
// the merger that conserves mass, volume, momentum and angular momentum, and the inelastic
// bounce (normal and tangential restitution, spins updated by the same impulse).
// Plain functions of two bodies; nothing here knows LAMMPS (see fix_rotsph_merge.*).
// Arguments are always passed in a fixed order (lower atom ID first), so every rank that
// evaluates a pair does the same floating-point operations. Reference: shared REFERENCE.md 8.
#ifndef PYROTSPH_HARD_SPHERE_H
#define PYROTSPH_HARD_SPHERE_H

#include <cmath>

namespace PyroSPH {

struct Sphere {
  double x[3], v[3], w[3];    // position [m], velocity [m/s], spin (angular velocity) [1/s]
  double m, r;                // mass [kg], radius [m]
};

namespace hs {

inline double dot(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline void cross(const double *a, const double *b, double *c)
{
  c[0] = a[1] * b[2] - a[2] * b[1];
  c[1] = a[2] * b[0] - a[0] * b[2];
  c[2] = a[0] * b[1] - a[1] * b[0];
}

// Moment of inertia of a homogeneous sphere.
inline double inertia(double m, double r) { return 0.4 * m * r * r; }

// Earliest time tau >= 0 at which |dx + dv tau| = R for a pair that does not overlap now
// (|dx| >= R) and approaches; returns a negative number if they do not touch (ever).
inline double contact_time(const double *dx, const double *dv, double R)
{
  const double b = dot(dx, dv);
  if (b >= 0.0) return -1.0;    // receding or at rest relative to each other
  const double a = dot(dv, dv);
  const double c = dot(dx, dx) - R * R;
  const double disc = b * b - a * c;
  if (disc < 0.0) return -1.0;    // they miss
  // smaller root of a t^2 + 2 b t + c = 0, in the cancellation-free form
  return c / (-b + std::sqrt(disc));
}

// Mutual escape condition of the method: f_v |dv|^2 < 2 G (m1 + m2) / (r1 + r2).
inline bool bound(const Sphere &a, const Sphere &b, double G, double fv)
{
  const double dv[3] = {b.v[0] - a.v[0], b.v[1] - a.v[1], b.v[2] - a.v[2]};
  return fv * dot(dv, dv) < 2.0 * G * (a.m + b.m) / (a.r + b.r);
}

// The would-be merger of a and b: mass, volume, momentum and angular momentum (orbital about
// the pair's centre of mass plus both spins) are conserved; it sits at the centre of mass.
inline Sphere merger(const Sphere &a, const Sphere &b)
{
  Sphere c;
  c.m = a.m + b.m;
  c.r = std::cbrt(a.r * a.r * a.r + b.r * b.r * b.r);
  const double fa = a.m / c.m, fb = b.m / c.m;
  for (int k = 0; k < 3; k++) {
    c.x[k] = fa * a.x[k] + fb * b.x[k];
    c.v[k] = fa * a.v[k] + fb * b.v[k];
  }
  // orbital part about the centre of mass: mu (dx x dv), mu = ma mb / M
  const double dx[3] = {b.x[0] - a.x[0], b.x[1] - a.x[1], b.x[2] - a.x[2]};
  const double dv[3] = {b.v[0] - a.v[0], b.v[1] - a.v[1], b.v[2] - a.v[2]};
  double L[3];
  cross(dx, dv, L);
  const double mu = a.m * fb;
  const double Ia = inertia(a.m, a.r), Ib = inertia(b.m, b.r), Ic = inertia(c.m, c.r);
  for (int k = 0; k < 3; k++) c.w[k] = (mu * L[k] + Ia * a.w[k] + Ib * b.w[k]) / Ic;
  return c;
}

// Rotational criterion of the method: f_w |omega|^2 <= G M / r^3 (sub-critical spin).
inline bool subcritical(const Sphere &c, double G, double fw)
{
  return fw * dot(c.w, c.w) <= G * c.m / (c.r * c.r * c.r);
}

// Inelastic hard-sphere bounce of two touching spheres with unit normal n (from a to b):
// an impulse J at the contact point reverses the normal relative velocity times en and
// multiplies the tangential relative velocity of the contact points by et. Both spins take
// the torque of the same impulse, so momentum and angular momentum are conserved exactly
// (et = 1: no tangential impulse, spins unchanged). Only acts if the pair approaches.
// Returns the normal relative speed before the bounce (> 0 if it acted).
inline double bounce(Sphere &a, Sphere &b, const double *n, double en, double et)
{
  const double dv[3] = {b.v[0] - a.v[0], b.v[1] - a.v[1], b.v[2] - a.v[2]};
  const double un = dot(dv, n);
  if (un >= 0.0) return 0.0;
  const double mu = a.m * b.m / (a.m + b.m);
  // relative velocity of the contact points: u = dv - (ra wa + rb wb) x n
  double s[3], sxn[3];
  for (int k = 0; k < 3; k++) s[k] = a.r * a.w[k] + b.r * b.w[k];
  cross(s, n, sxn);
  double ut[3];
  for (int k = 0; k < 3; k++) ut[k] = dv[k] - sxn[k] - un * n[k];
  // normal: J_n = -(1 + en) mu u_n; tangential: d u_t = J_t (1/mu + ra^2/Ia + rb^2/Ib) / ... ,
  // with I = 0.4 m r^2 this is J_t (1/ma + 1/mb)(1 + 2.5) = 3.5 J_t / mu
  double J[3];
  for (int k = 0; k < 3; k++) J[k] = -(1.0 + en) * mu * un * n[k] - (1.0 - et) * mu * ut[k] / 3.5;
  double nxJ[3];
  cross(n, J, nxJ);
  const double Ia = inertia(a.m, a.r), Ib = inertia(b.m, b.r);
  for (int k = 0; k < 3; k++) {
    a.v[k] -= J[k] / a.m;
    b.v[k] += J[k] / b.m;
    // torque of -J at ra n on a, of +J at -rb n on b
    a.w[k] -= a.r * nxJ[k] / Ia;
    b.w[k] -= b.r * nxJ[k] / Ib;
  }
  return -un;
}

// Push an overlapping pair apart along the line of centres until they touch, each moved
// inversely to its mass (the centre of mass and the momentum stay). n: unit vector a -> b,
// depth = R - |dx| > 0.
inline void repel(Sphere &a, Sphere &b, const double *n, double depth)
{
  const double M = a.m + b.m;
  for (int k = 0; k < 3; k++) {
    a.x[k] -= depth * (b.m / M) * n[k];
    b.x[k] += depth * (a.m / M) * n[k];
  }
}

// Drift both spheres by tau to their contact, bounce there on the line of centres, drift back by
// tau with the new velocities: at the end of the step the positions are those of the exact
// ballistic bounce; momentum and angular momentum are conserved.
inline void bounce_at_contact(Sphere &a, Sphere &b, double tau, double en, double et)
{
  for (int k = 0; k < 3; k++) {
    a.x[k] += a.v[k] * tau;
    b.x[k] += b.v[k] * tau;
  }
  double n[3] = {b.x[0] - a.x[0], b.x[1] - a.x[1], b.x[2] - a.x[2]};
  const double d = std::sqrt(dot(n, n));
  if (d > 0.0) {
    for (int k = 0; k < 3; k++) n[k] /= d;
    bounce(a, b, n, en, et);
  }
  for (int k = 0; k < 3; k++) {
    a.x[k] -= a.v[k] * tau;
    b.x[k] -= b.v[k] * tau;
  }
}
}    // namespace hs
}    // namespace PyroSPH
#endif
