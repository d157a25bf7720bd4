// pyrotsph: pair_style rotsph/solid — its arguments: the pair_style keywords (switches, artificial
// viscosity and stress, schemes, numerics) and pair_coeff (a material per atom type). The
// derivatives themselves are in pair_rotsph_solid.cpp.
#include "pair_rotsph_solid.h"

#include "atom.h"
#include "domain.h"
#include "error.h"
#include "utils.h"

#include <cstring>

using namespace LAMMPS_NS;
using namespace PyroSPH;

namespace {
// The readers of the keyword values: each takes the value after arg[i] (i moves on to it).
bool yesno(LAMMPS *lmp, int narg, char **arg, int &i, const char *key)
{
  if (i + 1 >= narg) lmp->error->all(FLERR, "pair_style rotsph/solid: keyword '{}' is missing its value", key);
  return utils::logical(FLERR, arg[++i], false, lmp) == 1;
}
double num(LAMMPS *lmp, int narg, char **arg, int &i, const char *key)
{
  if (i + 1 >= narg) lmp->error->all(FLERR, "pair_style rotsph/solid: keyword '{}' is missing its value", key);
  return utils::numeric(FLERR, arg[++i], false, lmp);
}
// one of two words: true for the first; what names the choice in the error message
bool choice(LAMMPS *lmp, int narg, char **arg, int &i, const char *key, const char *what, const char *first,
            const char *second)
{
  if (i + 1 >= narg) lmp->error->all(FLERR, "pair_style rotsph/solid: keyword '{}' is missing its value", key);
  const std::string v = arg[++i];
  if (v == first) return true;
  if (v != second)
    lmp->error->all(FLERR, "pair_style rotsph/solid: unknown {} '{}' ({}, {})", what, v, first, second);
  return false;
}
}    // namespace

void PairRotSPHSolid::settings(int narg, char **arg)
{
  for (int i = 0; i < narg; i++)
    if (!switch_keyword(narg, arg, i) && !viscosity_keyword(narg, arg, i) && !scheme_keyword(narg, arg, i) &&
        !numerics_keyword(narg, arg, i))
      error->all(FLERR, "pair_style rotsph/solid: unknown keyword '{}'", arg[i]);
  if (balsara && !av) error->all(FLERR, "pair_style rotsph/solid: balsara yes needs artificial viscosity (av is off)");
  if (domain->box_exist) StateView::ensure(lmp);
}

// The terms switched on or off (yes/no keywords); false: not one of them.
bool PairRotSPHSolid::switch_keyword(int narg, char **arg, int &i)
{
  const std::string k = arg[i];
  if (k == "strength") strength = yesno(lmp, narg, arg, i, "strength");
  else if (k == "correction") correction = yesno(lmp, narg, arg, i, "correction");
  else if (k == "balsara") balsara = yesno(lmp, narg, arg, i, "balsara");
  else if (k == "fracture") fracture = yesno(lmp, narg, arg, i, "fracture");
  else if (k == "evolve_h") evolve_h = yesno(lmp, narg, arg, i, "evolve_h");
  else if (k == "hooke_rotation") hooke_rotation = yesno(lmp, narg, arg, i, "hooke_rotation");
  else return false;
  return true;
}

// Artificial viscosity and artificial stress; false: not one of their keywords.
bool PairRotSPHSolid::viscosity_keyword(int narg, char **arg, int &i)
{
  const std::string k = arg[i];
  if (k == "av") {
    if (i + 1 < narg && std::string(arg[i + 1]) == "off") {
      av = false;
      i++;
    } else {
      av_alpha = num(lmp, narg, arg, i, "av");
      av_beta = num(lmp, narg, arg, i, "av (beta)");
      if (av_alpha < 0.0 || av_beta < 0.0)
        error->all(FLERR, "pair_style rotsph/solid: av alpha and beta must be >= 0, got {} {}", av_alpha, av_beta);
      av = (av_alpha > 0.0 || av_beta > 0.0);
    }
  } else if (k == "astress") {
    if (i + 1 < narg && std::string(arg[i + 1]) == "off") {
      astress = false;
      i++;
    } else {
      as_eps = num(lmp, narg, arg, i, "astress");
      as_n = num(lmp, narg, arg, i, "astress (n)");
      if (as_eps < 0.0 || as_n <= 0.0)
        error->all(FLERR, "pair_style rotsph/solid: astress needs eps >= 0 and n > 0, got {} {}", as_eps, as_n);
      astress = as_eps > 0.0;
    }
  } else if (k == "astress_eta") {
    as_eta = num(lmp, narg, arg, i, "astress_eta");
    if (as_eta <= 0.0) error->all(FLERR, "pair_style rotsph/solid: astress_eta must be > 0, got {}", as_eta);
  } else
    return false;
  return true;
}

// The choices of scheme (energy equation, shear pairs, correction fallback, h of the damage
// growth); false: not one of them.
bool PairRotSPHSolid::scheme_keyword(int narg, char **arg, int &i)
{
  const std::string k = arg[i];
  if (k == "energy") {
    energy_compatible = !choice(lmp, narg, arg, i, "energy", "energy scheme", "standard", "compatible");
  } else if (k == "shear_pairs") {
    shear_body = choice(lmp, narg, arg, i, "shear_pairs", "shear_pairs", "body", "all");
  } else if (k == "correction_fallback") {
    corr_identity = !choice(lmp, narg, arg, i, "correction_fallback", "correction_fallback", "pinv", "identity");
  } else if (k == "damage_h") {
    damage_h_initial = choice(lmp, narg, arg, i, "damage_h", "damage_h", "initial", "current");
  } else
    return false;
  return true;
}

// The numerical constants (h growth of the neighbour reach, pseudo-inverse tolerance) and the
// pair list's builder; false: not one of them.
bool PairRotSPHSolid::numerics_keyword(int narg, char **arg, int &i)
{
  const std::string k = arg[i];
  if (k == "hgrow") {
    hgrow = num(lmp, narg, arg, i, "hgrow");
    // the ghost reach is 2 hgrow max(h) + skin: past tenfold growth between set-ups it serves no
    // run, and a huge factor overflows LAMMPS's communication buffers (found by tests/test_fuzz.py)
    if (hgrow < 1.0 || hgrow > 10.0)
      error->all(FLERR, "pair_style rotsph/solid: hgrow must be in [1, 10], got {}", hgrow);
  } else if (k == "list") {
    own_list = choice(lmp, narg, arg, i, "list", "list", "own", "lammps");
  } else if (k == "pinv_tol") {
    pinv_tol = num(lmp, narg, arg, i, "pinv_tol");
    if (pinv_tol <= 0.0 || pinv_tol >= 1.0) error->all(FLERR, "pair_style rotsph/solid: pinv_tol must be in (0,1), got {}", pinv_tol);
  } else
    return false;
  return true;
}

// pair_coeff I J material [keyword value ...]: material of the types in I (with J == I or *).
void PairRotSPHSolid::coeff(int narg, char **arg)
{
  if (narg < 3) error->all(FLERR, "pair_coeff for rotsph/solid: expected 'pair_coeff I J material [keyword value ...]'");
  if (!allocated) allocate();
  int ilo, ihi, jlo, jhi;
  utils::bounds(FLERR, arg[0], 1, atom->ntypes, ilo, ihi, error);
  utils::bounds(FLERR, arg[1], 1, atom->ntypes, jlo, jhi, error);
  const Material m = parse_material(lmp, narg - 2, arg + 2);
  int count = 0;
  for (int i = ilo; i <= ihi; i++) {
    if (i < jlo || i > jhi)
      error->all(FLERR, "pair_coeff for rotsph/solid: a material belongs to a type; use I I or * *");
    mats[i] = m;
    has_mat[i] = 1;
    count++;
  }
  // Pairs need no coefficients of their own; init_style() names any type without a material.
  for (int i = 1; i <= atom->ntypes; i++)
    for (int j = 1; j <= atom->ntypes; j++) setflag[i][j] = 1;
  if (count == 0) error->all(FLERR, "pair_coeff for rotsph/solid: no atom types in range");
}
