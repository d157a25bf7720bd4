// pyrotsph: when the SPH neighbour list must be rebuilt, from relative displacements.
//
// The size list holds the pairs with r < h_i + h_j + skin at its build. A pair outside it can
// enter the kernel support h_i + h_j only if |d_i - d_j| + dh_i + dh_j > skin (d: displacement,
// dh: growth of h since the build). LAMMPS bounds |d_i - d_j| by 2 max |d| over all particles,
// so late in an impact one fast ejectum rebuilds the list of every particle at every step.
// Here the bound is taken per pair of neighbouring cells of edge L >= 2 max h, binned at the
// current positions, so that a pair inside its support lies in one cell or in two adjacent ones:
// the diagonal of the box that holds both cells' displacement vectors, plus both cells' largest
// dh. A part of the flow that moves as a whole (the impactor in flight, a stream of ejecta)
// rebuilds nothing; only relative motion counts.
#ifndef PYROTSPH_RENEIGHBOR_H
#define PYROTSPH_RENEIGHBOR_H

namespace PyroSPH {

//! Values per ghost in the records its owner sends: x (3) [m], the displacement since the
//! build (3) [m], the growth of h since the build [m].
constexpr int RENEIGH_RECORD = 7;

//! The particles a bound is taken over: the local atoms from their positions x, their positions
//! xhold and h hhold at the build [m] and their h [m] (read in place, no copy); the ghosts from
//! the records their owners sent (nghost x RENEIGH_RECORD doubles).
struct DisplacementSource {
  int nlocal;
  const double *const *x, *const *xhold;
  const double *h, *hhold;
  int nghost;
  const double *ghost_records;
};

//! The largest bound on |d_i - d_j| + dh_i + dh_j [m] over the pairs of particles that lie in
//! one cell or in two adjacent cells of edge L [m].
double relative_displacement_bound(const DisplacementSource &src, double L);

//! The ranks' sub-domains at the last build (an orthogonal brick of ranks) and, per rank, how far
//! its local atoms now lie outside its sub-domain along each axis [m]: for x, y, z the largest
//! lo_k - x_k and the largest x_k - hi_k, at least 0.
struct SubDomains {
  int nprocs, me;
  const double *box;    // 6 per rank: lo x y z, hi x y z [m]
  const double *out;    // 6 per rank, `stride` apart: below lo x y z, above hi x y z [m]
  int stride;
  double dmax_me;       // the largest displacement of this rank's atoms since the build [m]
};

//! Whether the ghosts of the last build still hold every pair of this rank's atoms with another
//! rank's within h_i + h_j <= reach [m]. LAMMPS's brick sends an atom to a rank when it lies within
//! cutghost [m] of that rank's sub-domain along every axis, so an atom that was not sent was
//! farther than cutghost along one axis, on one side. Along that axis the other rank's atoms
//! reach no farther out than its `out`, so the atom is clear of all of them while its distance
//! to the sub-domain along that axis, less `out`, stays above reach. A global bound (2 max |d| <=
//! cutghost - reach) lets one fast ejectum anywhere decide; this one only motion across the
//! boundaries between ranks. Each rank checks its own atoms; the answer is this rank's.
bool ghosts_cover(int nlocal, const double *const *x, const double *const *xhold, const SubDomains &d,
                  double cutghost, double reach);

}    // namespace PyroSPH
#endif
