// pyrotsph: material presets and keyword parsing (see docs/pair_rotsph_solid.md).
#include "material.h"

#include "error.h"
#include "lammps.h"
#include "utils.h"

#include <cmath>

using namespace LAMMPS_NS;

namespace PyroSPH {

double Material::bulk_modulus() const
{
  switch (eos.kind) {
    case EosKind::TILLOTSON: return eos.till.A;
    case EosKind::LINEAR: return eos.lin.c0 * eos.lin.c0 * rho0;
    default: return 0.0;
  }
}

double Material::longitudinal_speed() const
{
  const double K = bulk_modulus(), mu = rheology.has_strength() ? rheology.shear : 0.0;
  return std::sqrt((K + 4.0 * mu / 3.0) / rho0);
}

double Material::young_modulus() const
{
  const double K = bulk_modulus(), mu = rheology.shear;
  return (3.0 * K + mu > 0.0) ? 9.0 * K * mu / (3.0 * K + mu) : 0.0;
}

std::string Material::describe() const
{
  const char *e = eos.kind == EosKind::TILLOTSON ? "tillotson"
      : eos.kind == EosKind::IDEALGAS            ? "idealgas"
                                                 : "linear";
  const char *r = rheology.kind == RheologyKind::NONE ? "none"
      : rheology.kind == RheologyKind::ELASTIC        ? "elastic"
                                                      : "vonmises";
  return fmt::format("{} (rho0 {:g} kg/m3, eos {}, rheology {}, shear {:g} Pa, fracture {})", name,
                     rho0, e, r, rheology.shear, fracture.enabled ? "weibull" : "none");
}

namespace {
  // Parse a strictly positive / non-negative / any real value for keyword `key`.
  double need(LAMMPS *lmp, int narg, char **arg, int &i, const char *key)
  {
    if (i + 1 >= narg)
      lmp->error->all(FLERR, "rotsph material: keyword '{}' is missing its value", key);
    return utils::numeric(FLERR, arg[++i], false, lmp);
  }
  void check_positive(LAMMPS *lmp, const char *key, double v)
  {
    if (!(v > 0.0) || !std::isfinite(v))
      lmp->error->all(FLERR, "rotsph material: '{}' must be positive and finite, got {:g}", key, v);
  }
  void check_nonneg(LAMMPS *lmp, const char *key, double v)
  {
    if (!(v >= 0.0) || !std::isfinite(v))
      lmp->error->all(FLERR, "rotsph material: '{}' must be >= 0 and finite, got {:g}", key, v);
  }
}    // namespace

namespace {
  // The named preset the keywords start from.
  Material preset_material(LAMMPS *lmp, const std::string &preset)
  {
    Material m;
    m.name = preset;
    if (preset == "basalt") {
      // defaults are basalt (shared/REFERENCE.md section 1)
    } else if (preset == "idealgas") {
      m.eos.kind = EosKind::IDEALGAS;
      m.rho0 = 1.0;
      m.rheology.kind = RheologyKind::NONE;
      m.rheology.shear = 0.0;
      m.fracture.enabled = false;
    } else if (preset == "linear") {
      // linear elastic solid p = c0^2 (rho - rho0), Hooke deviatoric stress, no yield, no fracture
      m.eos.kind = EosKind::LINEAR;
      m.rho0 = 1.0;
      m.rheology.kind = RheologyKind::ELASTIC;
      m.rheology.shear = 0.0;
      m.fracture.enabled = false;
    } else {
      lmp->error->all(FLERR, "rotsph material: unknown material '{}' (known: basalt, idealgas, linear)",
                      preset);
    }
    return m;
  }

  // The keywords that choose a model (eos, rheology, fracture); false: not one of them.
  bool model_keyword(LAMMPS *lmp, int narg, char **arg, int &i, Material &m)
  {
    const std::string k = arg[i];
    if (k == "eos") {
      if (i + 1 >= narg) lmp->error->all(FLERR, "rotsph material: keyword 'eos' is missing its value");
      const std::string v = arg[++i];
      if (v == "tillotson") m.eos.kind = EosKind::TILLOTSON;
      else if (v == "idealgas") m.eos.kind = EosKind::IDEALGAS;
      else if (v == "linear") m.eos.kind = EosKind::LINEAR;
      else lmp->error->all(FLERR, "rotsph material: unknown eos '{}' (tillotson, idealgas, linear)", v);
    } else if (k == "rheology") {
      if (i + 1 >= narg)
        lmp->error->all(FLERR, "rotsph material: keyword 'rheology' is missing its value");
      const std::string v = arg[++i];
      if (v == "none") m.rheology.kind = RheologyKind::NONE;
      else if (v == "elastic") m.rheology.kind = RheologyKind::ELASTIC;
      else if (v == "vonmises") m.rheology.kind = RheologyKind::VONMISES;
      else lmp->error->all(FLERR, "rotsph material: unknown rheology '{}' (none, elastic, vonmises)", v);
    } else if (k == "fracture") {
      if (i + 1 >= narg)
        lmp->error->all(FLERR, "rotsph material: keyword 'fracture' is missing its value");
      const std::string v = arg[++i];
      if (v == "none") m.fracture.enabled = false;
      else if (v == "weibull") m.fracture.enabled = true;
      else lmp->error->all(FLERR, "rotsph material: unknown fracture '{}' (none, weibull)", v);
    } else
      return false;
    return true;
  }

  // The constants of the equations of state (rho0, Tillotson, ideal gas, linear); false: not one.
  bool eos_keyword(LAMMPS *lmp, int narg, char **arg, int &i, Material &m)
  {
    auto &t = m.eos.till;
    const std::string k = arg[i];
    if (k == "rho0") {
      m.rho0 = need(lmp, narg, arg, i, "rho0");
      check_positive(lmp, "rho0", m.rho0);
    } else if (k == "till_A") { t.A = need(lmp, narg, arg, i, "till_A"); check_positive(lmp, "till_A", t.A);
    } else if (k == "till_B") { t.B = need(lmp, narg, arg, i, "till_B"); check_nonneg(lmp, "till_B", t.B);
    } else if (k == "till_a") { t.a = need(lmp, narg, arg, i, "till_a"); check_nonneg(lmp, "till_a", t.a);
    } else if (k == "till_b") { t.b = need(lmp, narg, arg, i, "till_b"); check_nonneg(lmp, "till_b", t.b);
    } else if (k == "till_alpha") { t.alpha = need(lmp, narg, arg, i, "till_alpha"); check_nonneg(lmp, "till_alpha", t.alpha);
    } else if (k == "till_beta") { t.beta = need(lmp, narg, arg, i, "till_beta"); check_nonneg(lmp, "till_beta", t.beta);
    } else if (k == "till_u0") { t.u0 = need(lmp, narg, arg, i, "till_u0"); check_positive(lmp, "till_u0", t.u0);
    } else if (k == "u_iv") { t.u_iv = need(lmp, narg, arg, i, "u_iv"); check_nonneg(lmp, "u_iv", t.u_iv);
    } else if (k == "u_cv") { t.u_cv = need(lmp, narg, arg, i, "u_cv"); check_positive(lmp, "u_cv", t.u_cv);
    } else if (k == "cs_floor") { t.cs_floor_frac = need(lmp, narg, arg, i, "cs_floor"); check_nonneg(lmp, "cs_floor", t.cs_floor_frac);
    } else if (k == "gamma") {
      m.eos.gas.gamma = need(lmp, narg, arg, i, "gamma");
      if (!(m.eos.gas.gamma > 1.0)) lmp->error->all(FLERR, "rotsph material: 'gamma' must be > 1, got {:g}", m.eos.gas.gamma);
    } else if (k == "c0") { m.eos.lin.c0 = need(lmp, narg, arg, i, "c0"); check_positive(lmp, "c0", m.eos.lin.c0);
    } else
      return false;
    return true;
  }

  // The constants of strength and fracture; false: not one of them.
  bool strength_keyword(LAMMPS *lmp, int narg, char **arg, int &i, Material &m)
  {
    const std::string k = arg[i];
    if (k == "shear") { m.rheology.shear = need(lmp, narg, arg, i, "shear"); check_nonneg(lmp, "shear", m.rheology.shear);
    } else if (k == "yield") { m.rheology.yield0 = need(lmp, narg, arg, i, "yield"); check_nonneg(lmp, "yield", m.rheology.yield0);
    } else if (k == "u_melt") { m.rheology.u_melt = need(lmp, narg, arg, i, "u_melt"); check_positive(lmp, "u_melt", m.rheology.u_melt);
    } else if (k == "weibull_k") { m.fracture.weibull_k = need(lmp, narg, arg, i, "weibull_k"); check_positive(lmp, "weibull_k", m.fracture.weibull_k);
    } else if (k == "weibull_m") { m.fracture.weibull_m = need(lmp, narg, arg, i, "weibull_m"); check_positive(lmp, "weibull_m", m.fracture.weibull_m);
    } else if (k == "cg_frac") {
      m.fracture.cg_frac = need(lmp, narg, arg, i, "cg_frac");
      if (!(m.fracture.cg_frac > 0.0 && m.fracture.cg_frac <= 1.0))
        lmp->error->all(FLERR, "rotsph material: 'cg_frac' must be in (0, 1], got {:g}", m.fracture.cg_frac);
    } else
      return false;
    return true;
  }
}    // namespace

Material parse_material(LAMMPS *lmp, int narg, char **arg)
{
  if (narg < 1)
    lmp->error->all(FLERR, "rotsph material: missing material name (basalt, idealgas or linear)");
  Material m = preset_material(lmp, arg[0]);
  for (int i = 1; i < narg; i++)
    if (!model_keyword(lmp, narg, arg, i, m) && !eos_keyword(lmp, narg, arg, i, m) &&
        !strength_keyword(lmp, narg, arg, i, m))
      lmp->error->all(FLERR, "rotsph material: unknown keyword '{}'", arg[i]);
  auto &t = m.eos.till;
  if (m.eos.kind == EosKind::TILLOTSON && !(t.u_cv > t.u_iv))
    lmp->error->all(FLERR, "rotsph material: u_cv ({:g}) must exceed u_iv ({:g})", t.u_cv, t.u_iv);
  t.rho0 = m.rho0;
  m.eos.lin.rho0 = m.rho0;
  if (m.rheology.kind == RheologyKind::NONE) m.rheology.shear = 0.0;
  return m;
}

}    // namespace PyroSPH
