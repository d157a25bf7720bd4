// pyrotsph: rheology of solids — Hooke's law for the deviatoric stress rate with the rotation
// (Jaumann) terms (optional), and von Mises plasticity with the melting reduction (OpenSPH form).
#ifndef PYROTSPH_RHEOLOGY_H
#define PYROTSPH_RHEOLOGY_H

#include "tensor.h"
#include <cmath>

namespace PyroSPH {

enum class RheologyKind { NONE, ELASTIC, VONMISES };

struct Rheology {
  RheologyKind kind = RheologyKind::VONMISES;
  double shear = 2.27e10;     // shear modulus mu [Pa]
  double yield0 = 3.5e9;      // von Mises yield strength Y0 [Pa]
  double u_melt = 3.4e6;      // melting specific energy [J/kg]

  bool has_strength() const { return kind != RheologyKind::NONE && shear > 0.0; }

  // dS/dt = 2 mu (eps_dot - tr(eps_dot)/3 I) + Omega S - S Omega, with the velocity gradient
  // L[a][b] = dv_a/dx_b (row-major), eps_dot = (L + L^T)/2, Omega = (L - L^T)/2.
  // ROT = false: without the rotation (Jaumann) terms, as OpenSPH (EquationTerm.cpp).
  template <bool ROT = true> inline void stress_rate(const double *L, const double *S, double *dS) const
  {
    if constexpr (!ROT) {
      const double tr3 = (L[0] + L[4] + L[8]) / 3.0, m2 = 2.0 * shear;
      dS[XX] = m2 * (L[0] - tr3);
      dS[YY] = m2 * (L[4] - tr3);
      dS[ZZ] = m2 * (L[8] - tr3);
      dS[XY] = m2 * 0.5 * (L[1] + L[3]);
      dS[XZ] = m2 * 0.5 * (L[2] + L[6]);
      dS[YZ] = m2 * 0.5 * (L[5] + L[7]);
      return;
    }
    const double tr3 = (L[0] + L[4] + L[8]) / 3.0;
    const double m2 = 2.0 * shear;
    const double O01 = 0.5 * (L[1] - L[3]), O02 = 0.5 * (L[2] - L[6]), O12 = 0.5 * (L[5] - L[7]);
    // (Omega S - S Omega) for symmetric S and antisymmetric Omega (O10 = -O01, ...)
    const double sxx = S[XX], syy = S[YY], szz = S[ZZ], sxy = S[XY], sxz = S[XZ], syz = S[YZ];
    const double rxx = 2.0 * (O01 * sxy + O02 * sxz);
    const double ryy = 2.0 * (-O01 * sxy + O12 * syz);
    const double rzz = 2.0 * (-O02 * sxz - O12 * syz);
    const double rxy = O01 * syy + O02 * syz - sxx * O01 + sxz * O12;
    const double rxz = O01 * syz + O02 * szz - sxx * O02 - sxy * O12;
    const double ryz = -O01 * sxz + O12 * szz - sxy * O02 - syy * O12;
    dS[XX] = m2 * (L[0] - tr3) + rxx;
    dS[YY] = m2 * (L[4] - tr3) + ryy;
    dS[ZZ] = m2 * (L[8] - tr3) + rzz;
    dS[XY] = m2 * 0.5 * (L[1] + L[3]) + rxy;
    dS[XZ] = m2 * 0.5 * (L[2] + L[6]) + rxz;
    dS[YZ] = m2 * 0.5 * (L[5] + L[7]) + ryz;
  }

  // Yield strength [Pa] at specific energy u and damage D.
  inline double yield(double u, double damage) const
  {
    double y = yield0 * (1.0 - u / u_melt);
    if (y < 0.0) y = 0.0;
    return y * (1.0 - damage);
  }

  // von Mises: S <- f S with f = min(Y / sqrt(3 J2), 1), J2 = S:S/2. Returns f.
  inline double plastic_limit(double *S, double u, double damage) const
  {
    if (kind != RheologyKind::VONMISES) return 1.0;
    const double y = yield(u, damage);
    const double j2 = 0.5 * sym_ddot(S, S);
    if (3.0 * j2 <= y * y) return 1.0;
    const double f = (j2 > 0.0) ? y / std::sqrt(3.0 * j2) : 0.0;
    for (int k = 0; k < 6; k++) S[k] *= f;
    return f;
  }
};

}    // namespace PyroSPH
#endif
