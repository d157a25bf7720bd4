#include "state.h"

#include "pages.h"

#include "atom.h"
#include "error.h"
#include "lammps.h"
#include "modify.h"

#include <cstdint>
#include <cstring>
#include <string>

using namespace LAMMPS_NS;

namespace PyroSPH {

namespace {
  struct Spec {
    const char *name;
    int cols;              // 0 = vector
    bool ghost;            // forwarded to ghosts (fix property/atom ... ghost yes)
    bool ghost_written;    // not forwarded, but the pair style writes it for ghosts (pointwise)
  };
  const Spec specs[] = {{"rho", 0, true, false},   {"e", 0, true, false},    {"S", 6, true, false},
                        {"D", 0, true, false},     {"drho", 0, false, false}, {"de", 0, false, false},
                        {"dS", 6, false, false},   {"dD", 0, false, false},  {"dh", 0, false, false},
                        {"p", 0, false, true},     {"cs", 0, false, true},   {"divv", 0, false, false},
                        // fracture: s = D^(1/3), the integrated damage variable, and ds/dt
                        {"D13", 0, false, false},  {"dD13", 0, false, false}};

  int lookup(LAMMPS *lmp, const Spec &s)
  {
    int flag, cols;
    const int idx = lmp->atom->find_custom(s.name, flag, cols);
    if (idx < 0) return -1;
    if (flag != 1 || cols != s.cols)
      lmp->error->all(FLERR,
                      "rotsph: per-atom array '{}' exists with the wrong kind (need a double {} "
                      "with {} columns)",
                      s.name, s.cols ? "array" : "vector", s.cols);
    return idx;
  }
}    // namespace

void StateView::ensure(LAMMPS *lmp)
{
  std::string ghost_args, other_args;
  for (const auto &s : specs) {
    if (lookup(lmp, s) >= 0) continue;
    std::string a = s.cols ? fmt::format(" d2_{} {}", s.name, s.cols) : fmt::format(" d_{}", s.name);
    (s.ghost ? ghost_args : other_args) += a;
  }
  if (!ghost_args.empty()) lmp->modify->add_fix("ROTSPH_STATE all property/atom" + ghost_args + " ghost yes");
  if (!other_args.empty()) lmp->modify->add_fix("ROTSPH_DERIV all property/atom" + other_args);
}

void StateView::refresh(LAMMPS *lmp)
{
  Atom *atom = lmp->atom;
  auto vec = [&](int k) { return atom->dvector[lookup(lmp, specs[k])]; };
  auto arr = [&](int k) { return atom->darray[lookup(lmp, specs[k])]; };
  for (const auto &s : specs)
    if (lookup(lmp, s) < 0)
      lmp->error->all(FLERR, "rotsph: per-atom array '{}' is missing (was fix ROTSPH_STATE deleted?)",
                      s.name);
  rho = vec(0);
  e = vec(1);
  S = arr(2);
  D = vec(3);
  drho = vec(4);
  de = vec(5);
  dS = arr(6);
  dD = vec(7);
  dh = vec(8);
  p = vec(9);
  cs = vec(10);
  divv = vec(11);
  D13 = vec(12);
  dD13 = vec(13);
}

namespace {
  bool ghost_written(const char *name)
  {
    for (const auto &s : specs)
      if (s.ghost_written && !strcmp(name, s.name)) return true;
    return false;
  }
}    // namespace

void release_free_slots(LAMMPS *lmp)
{
  Atom *atom = lmp->atom;
  // arrays that ghosts carry (and p, c_s): nothing past nlocal + nghost; the others: past nlocal
  const int nlocal = atom->nlocal, nall = nlocal + atom->nghost, nmax = atom->nmax;
  auto first = [&](bool ghost) { return ghost ? nall : nlocal; };
  for (int k = 0; k < atom->ndvector; k++)
    if (atom->dvector[k]) {
      const int n0 = first(atom->dvghost[k] || ghost_written(atom->dvname[k]));
      if (n0 < nmax) release_pages(atom->dvector[k] + n0, atom->dvector[k] + nmax);
    }
  for (int k = 0; k < atom->nivector; k++)
    if (atom->ivector[k]) {
      const int n0 = first(atom->ivghost[k]);
      if (n0 < nmax) release_pages(atom->ivector[k] + n0, atom->ivector[k] + nmax);
    }
  // (the rows of a per-atom array are contiguous: memory->create's one block)
  for (int k = 0; k < atom->ndarray; k++)
    if (atom->darray[k]) {
      const int n0 = first(atom->daghost[k]);
      const size_t c = atom->dcols[k];
      if (n0 < nmax) release_pages(atom->darray[k][0] + n0 * c, atom->darray[k][0] + nmax * c);
    }
}

}    // namespace PyroSPH
