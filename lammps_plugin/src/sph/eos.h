// pyrotsph: equations of state p(rho, u) and sound speed c(rho, u). SI units.
// Tillotson (1962) in the convention of OpenSPH (shared/REFERENCE.md section 2), an ideal gas
// (shock-tube tests) and a linear elastic EOS p = c0^2 (rho - rho0) (the rubber-ring test).
#ifndef PYROTSPH_EOS_H
#define PYROTSPH_EOS_H

#include <cmath>

namespace PyroSPH {

struct Tillotson {
  double rho0 = 2700.0;     // reference density [kg/m^3]
  double A = 2.67e10;       // [Pa] (bulk modulus)
  double B = 2.67e10;       // [Pa]
  double a = 0.5, b = 1.5;  // dimensionless
  double alpha = 5.0, beta = 5.0;
  double u0 = 4.87e8;       // [J/kg]
  double u_iv = 4.72e6;     // incipient vaporisation [J/kg]
  double u_cv = 1.82e7;     // complete vaporisation [J/kg]
  // OpenSPH floors the sound speed at this fraction of sqrt(A/rho0) so that expanded, cold
  // material keeps a finite CFL signal speed.
  double cs_floor_frac = 0.5;

  // compressed branch and its partial derivatives
  inline void compressed(double rho, double u, double &p, double &dpdrho, double &dpdu) const
  {
    const double eta = rho / rho0, mu = eta - 1.0;
    const double w = u / (u0 * eta * eta) + 1.0;
    const double bw = b / w;
    p = (a + bw) * rho * u + A * mu + B * mu * mu;
    dpdrho = (a + bw) * u + 2.0 * b * u * (w - 1.0) / (w * w) + (A + 2.0 * B * mu) / rho0;
    dpdu = rho * (a + bw - b * (w - 1.0) / (w * w));
  }

  // expanded branch and its partial derivatives
  inline void expanded(double rho, double u, double &p, double &dpdrho, double &dpdu) const
  {
    const double eta = rho / rho0, mu = eta - 1.0;
    const double w = u / (u0 * eta * eta) + 1.0;
    const double x = rho0 / rho - 1.0, dxdrho = -(x + 1.0) / rho;
    const double Z = std::exp(-alpha * x * x), Y = std::exp(-beta * x);
    const double bracket = b * rho * u / w + A * mu * Y;
    p = a * rho * u + bracket * Z;
    const double dbracket = b * u / w + 2.0 * b * u * (w - 1.0) / (w * w) + A * Y / rho0 -
        A * mu * Y * beta * dxdrho;
    dpdrho = a * u + Z * dbracket + bracket * Z * (-2.0 * alpha * x) * dxdrho;
    dpdu = a * rho + Z * b * rho * (1.0 / w - (w - 1.0) / (w * w));
  }

  inline void evaluate(double rho, double u, double &p, double &cs) const
  {
    double dpdrho, dpdu;
    if (rho >= rho0 || u <= u_iv) {
      compressed(rho, u, p, dpdrho, dpdu);
    } else if (u >= u_cv) {
      expanded(rho, u, p, dpdrho, dpdu);
    } else {
      double pc, dc_r, dc_u, pe, de_r, de_u;
      compressed(rho, u, pc, dc_r, dc_u);
      expanded(rho, u, pe, de_r, de_u);
      const double inv = 1.0 / (u_cv - u_iv);
      p = ((u - u_iv) * pe + (u_cv - u) * pc) * inv;
      dpdrho = ((u - u_iv) * de_r + (u_cv - u) * dc_r) * inv;
      dpdu = ((u - u_iv) * de_u + (u_cv - u) * dc_u) * inv + (pe - pc) * inv;
    }
    const double c2 = dpdrho + p / (rho * rho) * dpdu;
    const double floor = cs_floor_frac * std::sqrt(A / rho0);
    cs = (c2 > floor * floor) ? std::sqrt(c2) : floor;
  }
};

struct IdealGas {
  double gamma = 1.4;
  inline void evaluate(double rho, double u, double &p, double &cs) const
  {
    p = (gamma - 1.0) * rho * u;
    cs = std::sqrt(std::fmax(gamma * (gamma - 1.0) * u, 0.0));
  }
};

struct LinearEos {
  double rho0 = 1.0, c0 = 1.0;    // [kg/m^3], [m/s]
  inline void evaluate(double rho, double, double &p, double &cs) const
  {
    p = c0 * c0 * (rho - rho0);
    cs = c0;
  }
};

enum class EosKind { TILLOTSON, IDEALGAS, LINEAR };

struct Eos {
  EosKind kind = EosKind::TILLOTSON;
  Tillotson till;
  IdealGas gas;
  LinearEos lin;
  inline void evaluate(double rho, double u, double &p, double &cs) const
  {
    switch (kind) {
      case EosKind::TILLOTSON: till.evaluate(rho, u, p, cs); break;
      case EosKind::IDEALGAS: gas.evaluate(rho, u, p, cs); break;
      default: lin.evaluate(rho, u, p, cs); break;
    }
  }
};

}    // namespace PyroSPH
#endif
