// pyrotsph: the SPH pair list: every pair with r < h_i + h_j + skin once, in the list of one of
// its two atoms (LAMMPS's half size list, newton off, has the same pairs).
//
// Why not LAMMPS's: its `neighbor multi` build meets every pair twice (a full stencil, then
// j > i) and walks linked bin lists; late in an impact, when the list is rebuilt at most steps,
// a build cost more than a pair evaluation (docs/performance.md). Here the atoms are
// counting-sorted by cell and their positions copied in that order. A pair of two atoms with
// h <= h_s (the 99th percentile of h) is met once, from the first in cell order, in a half
// stencil; an atom with a larger h finds its pairs with smaller ones, and with larger ones
// after it, in a stencil of its own reach. Pairs of two ghosts are left out (neither atom's
// sums are kept on this rank), and so are the ghosts out of reach of every local atom. The
// cells are rows along z, the fastest axis of the lattices' index order: a list then meets its
// atoms nearly in index order, as LAMMPS's own does, and the pair loop reads its j atoms nearly
// in sequence.
#ifndef PYROTSPH_PAIR_LIST_H
#define PYROTSPH_PAIR_LIST_H

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <vector>

namespace PyroSPH {

class PairList {
 public:
  // Rebuild from the positions x [m] and smoothing lengths h [m] of nall atoms, the first
  // nlocal of them local (the rest ghosts); skin [m] >= 0.
  void build(int nlocal, int nall, const double *const *x, const double *h, double skin);

  int inum() const { return static_cast<int>(ilist_.size()); }    // atoms that have a list
  const int *ilist() const { return ilist_.data(); }
  const int *numneigh() const { return numneigh_.data(); }    // by atom index
  int *const *firstneigh() const { return first_.data(); }    // by atom index
  std::size_t pairs() const { return npairs_; }
  int nall() const { return nall_; }
  double bytes() const;

 private:
  int nall_ = -1;
  std::size_t npairs_ = 0;    // entries of neigh_ in use
  std::vector<int> ilist_, numneigh_;
  // the lists' entries, one after the other: malloc'd and grown by realloc, never zero-filled, so
  // only the entries written take memory (a std::vector's resize zeroes its new room, and it
  // grew by doubling: up to 2x the entries resident, and 3x while it copied)
  struct Entries {
    int *data = nullptr;
    std::size_t cap = 0;
    Entries() = default;
    Entries(const Entries &) = delete;
    Entries &operator=(const Entries &) = delete;
    ~Entries() { std::free(data); }
    void fit(std::size_t n);             // room for n entries (keeps the first ones)
    void release_after(std::size_t n);   // give the whole pages past entry n back
  } neigh_;
  std::vector<int *> first_;
  std::vector<std::size_t> off_;
  // scratch of a build, kept between builds but without memory (release_scratch): sort keys,
  // sorted atoms (x, y, z, h), their flags and indices, the occupied cells (key, first sorted
  // atom), the lists' offsets
  std::vector<uint64_t> key_, key2_;
  std::vector<int> idx_, idx2_, flag_;
  std::vector<double> pos_, hq_;
  std::vector<uint64_t> ckey_;
  std::vector<int> cstart_, rowfirst_;
  // after a build: the scratch's pages go back to the system (76 B per atom slot, 7.6 MB at
  // 100k on 1 rank); every build writes its scratch before it reads it
  void release_scratch();
};

}    // namespace PyroSPH
#endif
