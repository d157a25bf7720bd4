// pyrotsph: the SPH pair list (pair_list.h).
#include "pair_list.h"

#include "hot.h"
#include "pages.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <new>
#if defined(__GNUC__) && defined(__x86_64__)
#include <immintrin.h>
#define PYROTSPH_SCAN_AVX512 1
#endif


namespace PyroSPH {

namespace {
constexpr int GHOST = 1, LARGE = 2;

// Stable LSD radix sort of (k, v) by k, 11 bits a pass, only the passes kmax's bits need. Stable:
// within a cell the atoms stay in index order, so the lists do not depend on the sort.
void radix_sort(std::vector<uint64_t> &k, std::vector<int> &v, std::vector<uint64_t> &k2,
                std::vector<int> &v2, uint64_t kmax)
{
  constexpr int B = 11;
  constexpr std::size_t NB = std::size_t(1) << B;
  const std::size_t n = k.size();
  k2.resize(n);
  v2.resize(n);
  std::vector<std::size_t> cnt(NB);
  for (int shift = 0; shift < 64 && (kmax >> shift) != 0; shift += B) {
    std::fill(cnt.begin(), cnt.end(), 0);
    for (std::size_t i = 0; i < n; i++) cnt[(k[i] >> shift) & (NB - 1)]++;
    std::size_t s = 0;
    for (std::size_t b = 0; b < NB; b++) {
      const std::size_t c = cnt[b];
      cnt[b] = s;
      s += c;
    }
    for (std::size_t i = 0; i < n; i++) {
      const std::size_t d = cnt[(k[i] >> shift) & (NB - 1)]++;
      k2[d] = k[i];
      v2[d] = v[i];
    }
    k.swap(k2);
    v.swap(v2);
  }
}
// The candidate test of PairList::build, 8 candidates at a time (AVX-512: the pairs' indices
// compressed in register, then stored whole, so `out` needs 8 entries of room past the pairs).
// The same test as the scalar loop, the same pairs in the same order; a candidate at exactly
// the cut can differ by round-off (FMA), and such a pair is a skin pair either way (r > h_i + h_j).
#ifdef PYROTSPH_SCAN_AVX512
__attribute__((target("avx512f,avx512vl"))) int *scan8(const double *X, const double *Yc, const double *Zc,
                                                        const double *H, const int *F, const int *I, int q0,
                                                        int q1, double xi, double yi, double zi, double hsk,
                                                        int skip, int *out)
{
  const __m512d vx = _mm512_set1_pd(xi), vy = _mm512_set1_pd(yi), vz = _mm512_set1_pd(zi),
                vh = _mm512_set1_pd(hsk);
  const __m256i vskip = _mm256_set1_epi32(skip);
  for (int q = q0; q < q1; q += 8) {
    // the last 8 or fewer: masked loads (nothing is read past q1)
    const __mmask8 in = q1 - q >= 8 ? __mmask8(0xff) : __mmask8((1u << (q1 - q)) - 1u);
    const __m512d dx = _mm512_sub_pd(vx, _mm512_maskz_loadu_pd(in, X + q));
    const __m512d dy = _mm512_sub_pd(vy, _mm512_maskz_loadu_pd(in, Yc + q));
    const __m512d dz = _mm512_sub_pd(vz, _mm512_maskz_loadu_pd(in, Zc + q));
    const __m512d cut = _mm512_add_pd(vh, _mm512_maskz_loadu_pd(in, H + q));
    const __m512d d2 = _mm512_fmadd_pd(dz, dz, _mm512_fmadd_pd(dy, dy, _mm512_mul_pd(dx, dx)));
    __mmask8 m = _mm512_mask_cmp_pd_mask(in, d2, _mm512_mul_pd(cut, cut), _CMP_LE_OQ);
    const __m256i f = _mm256_maskz_loadu_epi32(in, F + q);
    m &= _mm256_testn_epi32_mask(f, vskip);
    const __m256i idx = _mm256_maskz_loadu_epi32(in, I + q);
    _mm256_storeu_si256(reinterpret_cast<__m256i *>(out), _mm256_maskz_compress_epi32(m, idx));
    out += __builtin_popcount(static_cast<unsigned>(m));
  }
  return out;
}
bool avx512()
{
  static const bool yes = [] {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
        !std::getenv("PYROTSPH_NO_AVX512");
  }();
  return yes;
}
#endif
}    // namespace

PYROTSPH_HOT void PairList::build(int nlocal, int nall, const double *const *x, const double *h, double skin)
{
  nall_ = nall;
  ilist_.clear();
  npairs_ = 0;
  numneigh_.assign(std::max(nall, 0), 0);
  first_.assign(std::max(nall, 0), nullptr);
  off_.assign(std::max(nall, 0), 0);
  if (nall <= 0) return;

  // the small class: h up to the 99th percentile (all of them when h is uniform)
  hq_.assign(h, h + nall);
  const std::size_t iq = static_cast<std::size_t>(0.99 * (nall - 1));
  std::nth_element(hq_.begin(), hq_.begin() + iq, hq_.end());
  const double hs = hq_[iq];
  double hmax = 0.0, lo[3] = {x[0][0], x[0][1], x[0][2]}, hi[3] = {lo[0], lo[1], lo[2]};
  double hloc = 0.0, llo[3] = {0.0, 0.0, 0.0}, lhi[3] = {0.0, 0.0, 0.0};
  for (int i = 0; i < nall; i++) {
    hmax = std::fmax(hmax, h[i]);
    for (int k = 0; k < 3; k++) {
      lo[k] = std::fmin(lo[k], x[i][k]);
      hi[k] = std::fmax(hi[k], x[i][k]);
    }
    if (i < nlocal) {
      hloc = std::fmax(hloc, h[i]);
      for (int k = 0; k < 3; k++) {
        llo[k] = i == 0 ? x[i][k] : std::fmin(llo[k], x[i][k]);
        lhi[k] = i == 0 ? x[i][k] : std::fmax(lhi[k], x[i][k]);
      }
    }
  }
  // A ghost farther from the local atoms' bounding box than its h + the largest local h + skin
  // has no pair here (pairs of two ghosts are left out): it is left out of the cells, so it
  // neither scans a stencil nor is met as a candidate. The ghost cutoff is 2 hcap + skin, about
  // twice the reach of most pairs, so that is about half of the ghosts. The grid and the classes
  // are those of all atoms, and the kept atoms keep their order: the lists are the same, entry
  // for entry.
  auto reaches_local = [&](int i) {
    if (i < nlocal) return true;
    if (nlocal == 0) return false;
    double d2 = 0.0;
    for (int k = 0; k < 3; k++) {
      const double d = std::fmax(0.0, std::fmax(llo[k] - x[i][k], x[i][k] - lhi[k]));
      d2 += d * d;
    }
    const double r = h[i] + hloc + skin;
    return d2 <= r * r;
  };
  // Cells: rows along z, the fastest axis of the lattices' index order (x slowest), so that a
  // list, visited row by row, meets its atoms nearly in index order, as LAMMPS's own does; the
  // pair loop's reads of atom j are then nearly sequential (an order of cubic cells cost it
  // 10-30 %). Edges: >= the reach of two small atoms along z (their pairs lie in one cell or
  // two adjacent ones), >= reach / T across, at most 2^20 cells a side; empty cells of padding
  // around keep every stencil inside the grid.
  const double reach = 2.0 * hs + skin;
  constexpr int T = 2;
  const int pad[3] = {T, T, 1};
  double inv[3];
  int64_t n[3];
  for (int k = 0; k < 3; k++) {
    double e = std::fmax(k == 2 ? reach : reach / T, (hi[k] - lo[k]) / double(1 << 20));
    if (!(e > 0.0)) e = 1.0;
    inv[k] = 1.0 / e;
    n[k] = static_cast<int64_t>(std::floor((hi[k] - lo[k]) * inv[k])) + 1;
  }
  const uint64_t Z = n[2] + 2 * pad[2], Y = n[1] + 2 * pad[1], YZ = Y * Z;
  auto cell = [&](double xk, int k) {
    const int64_t c = static_cast<int64_t>((xk - lo[k]) * inv[k]);
    return std::min(std::max(c, int64_t(0)), n[k] - 1) + pad[k];
  };
  key_.resize(nall);
  idx_.resize(nall);
  uint64_t kmax = 0;
  int nkeep = 0;
  for (int i = 0; i < nall; i++) {
    if (!reaches_local(i)) continue;
    key_[nkeep] = uint64_t(cell(x[i][0], 0)) * YZ + uint64_t(cell(x[i][1], 1)) * Z + uint64_t(cell(x[i][2], 2));
    idx_[nkeep] = i;
    kmax = std::max(kmax, key_[nkeep]);
    nkeep++;
  }
  key_.resize(nkeep);
  idx_.resize(nkeep);
  radix_sort(key_, idx_, key2_, idx2_, kmax);

  // the sorted atoms (x, y, z, h: one array after the other, for the vector test), their flags,
  // and the occupied cells
  const std::size_t nk = static_cast<std::size_t>(nkeep);
  pos_.resize(4 * nk);
  flag_.resize(nkeep);
  ckey_.clear();
  cstart_.clear();
  for (int p = 0; p < nkeep; p++) {
    const int i = idx_[p];
    pos_[p] = x[i][0];
    pos_[nk + p] = x[i][1];
    pos_[2 * nk + p] = x[i][2];
    pos_[3 * nk + p] = h[i];
    flag_[p] = (i >= nlocal ? GHOST : 0) | (h[i] > hs ? LARGE : 0);
    if (p == 0 || key_[p] != key_[p - 1]) {
      ckey_.push_back(key_[p]);
      cstart_.push_back(p);
    }
  }
  const int m = static_cast<int>(ckey_.size());
  cstart_.push_back(nkeep);
  // the rows' first occupied cells (rows by x, then y, cells in a row by z): row r's cells are
  // ckey_[rowfirst_[r] .. rowfirst_[r + 1]). The table is dense, so only while it is at most
  // max(4 nall, 4096) rows; beyond (a far atom spreads the grid) a row is found by bisection.
  const uint64_t nrows = uint64_t(n[0] + 2 * pad[0]) * Y;
  const bool dense = double(nrows) <= std::fmax(4.0 * nall, 4096.0);
  if (dense) {
    rowfirst_.assign(nrows + 1, 0);
    for (int c = 0; c < m; c++) rowfirst_[ckey_[c] / Z + 1]++;
    for (uint64_t r = 0; r < nrows; r++) rowfirst_[r + 1] += rowfirst_[r];
  } else {
    rowfirst_.clear();
    rowfirst_.shrink_to_fit();
  }
  // the sorted atoms of the cells of row r with z cells in [za, zb]
  auto run = [&](uint64_t r, int64_t za, int64_t zb, int &q0, int &q1) {
    int c0, c;
    if (dense) {
      const int c1 = rowfirst_[r + 1];
      c0 = rowfirst_[r];
      while (c0 < c1 && int64_t(ckey_[c0] % Z) < za) c0++;
      c = c0;
      while (c < c1 && int64_t(ckey_[c] % Z) <= zb) c++;
    } else {
      const auto a = std::lower_bound(ckey_.begin(), ckey_.end(), r * Z + uint64_t(za));
      c0 = static_cast<int>(a - ckey_.begin());
      c = static_cast<int>(std::upper_bound(a, ckey_.end(), r * Z + uint64_t(zb)) - ckey_.begin());
    }
    q0 = cstart_[c0];
    q1 = cstart_[c];
  };
  const double *PX = pos_.data(), *PY = PX + nk, *PZ = PY + nk, *PH = PZ + nk;
#ifdef PYROTSPH_SCAN_AVX512
  const bool vec = avx512();
#endif
  const int *F = flag_.data();
  // candidates q in [q0, q1) of the atom at sorted p: within h_i + h_j + skin (LAMMPS's
  // size-list test, <=); `skip`: flags that leave a candidate out
  auto scan = [&](int p, int q0, int q1, int skip) {
    if (q1 <= q0) return;
    // room for every candidate, + 8 for the vector loop's whole stores
    const std::size_t room = static_cast<std::size_t>(q1 - q0) + 8;
    if (npairs_ + room > neigh_.cap) neigh_.fit(std::max(neigh_.cap + neigh_.cap / 2, npairs_ + room) + 1024);
    const double xi = PX[p], yi = PY[p], zi = PZ[p], hsk = PH[p] + skin;
    int *out = neigh_.data + npairs_;
    const int *I = idx_.data();
#ifdef PYROTSPH_SCAN_AVX512
    if (vec) {
      out = scan8(PX, PY, PZ, PH, F, I, q0, q1, xi, yi, zi, hsk, skip, out);
      npairs_ = static_cast<std::size_t>(out - neigh_.data);
      return;
    }
#endif
    // branch-free: every candidate is written, and the end moves on only for a pair
    for (int q = q0; q < q1; q++) {
      const double dx = xi - PX[q], dy = yi - PY[q], dz = zi - PZ[q];
      const double cut = hsk + PH[q];
      *out = I[q];
      out += (dx * dx + dy * dy + dz * dz <= cut * cut) & ((F[q] & skip) == 0);
    }
    npairs_ = static_cast<std::size_t>(out - neigh_.data);
  };
  auto close_list = [&](int p, std::size_t off) {
    const int i = idx_[p];
    const int cnt = static_cast<int>(npairs_ - off);
    if (cnt == 0) return;
    ilist_.push_back(i);
    numneigh_[i] = cnt;
    off_[i] = off;
  };

  // small atoms, cell by cell, in a half stencil: the cell's own row at dz = 0..1 (its own
  // cell after p), the rows dy = 1..T at dx = 0 and dy = -T..T at dx = 1..T, each at dz = -1..1
  constexpr int NR = 1 + T + T * (2 * T + 1);
  int rdx[NR], rdy[NR];
  {
    int r = 0;
    rdx[r] = 0, rdy[r] = 0, r++;
    for (int dy = 1; dy <= T; dy++) rdx[r] = 0, rdy[r] = dy, r++;
    for (int dx = 1; dx <= T; dx++)
      for (int dy = -T; dy <= T; dy++) rdx[r] = dx, rdy[r] = dy, r++;
  }
  for (int c = 0; c < m; c++) {
    const uint64_t kc = ckey_[c], row = kc / Z;
    const int64_t cz = int64_t(kc % Z);
    int q0[NR], q1[NR];
    run(row, cz, cz + 1, q0[0], q1[0]);
    for (int r = 1; r < NR; r++)
      run(row + int64_t(rdx[r]) * int64_t(Y) + rdy[r], cz - 1, cz + 1, q0[r], q1[r]);
    for (int p = cstart_[c]; p < cstart_[c + 1]; p++) {
      if (F[p] & LARGE) continue;
      const int skip = LARGE | ((F[p] & GHOST) ? GHOST : 0);
      const std::size_t off = npairs_;
      scan(p, p + 1, q1[0], skip);
      for (int r = 1; r < NR; r++) scan(p, q0[r], q1[r], skip);
      close_list(p, off);
    }
  }
  // large atoms: every small partner, and the large ones after them in sorted order, within a
  // stencil of their own reach h_i + max h + skin
  for (int p = 0; p < nkeep; p++) {
    if (!(F[p] & LARGE)) continue;
    const double R = PH[p] + hmax + skin;
    const int64_t ic[3] = {int64_t(key_[p] / YZ), int64_t((key_[p] / Z) % Y), int64_t(key_[p] % Z)};
    int64_t a[3], b[3];
    for (int k = 0; k < 3; k++) {
      const int64_t w = static_cast<int64_t>(std::ceil(R * inv[k]));
      a[k] = std::max(ic[k] - w, int64_t(pad[k]));
      b[k] = std::min(ic[k] + w, n[k] - 1 + pad[k]);
    }
    const int ghost = (F[p] & GHOST) ? GHOST : 0;
    const std::size_t off = npairs_;
    for (int64_t ix = a[0]; ix <= b[0]; ix++)
      for (int64_t iy = a[1]; iy <= b[1]; iy++) {
        int r0, r1;
        run(uint64_t(ix) * Y + uint64_t(iy), a[2], b[2], r0, r1);
        // small partners anywhere; large ones only after p (the other finds the pair otherwise)
        scan(p, r0, std::min(r1, p), LARGE | ghost);
        scan(p, std::max(r0, p + 1), r1, ghost);
      }
    close_list(p, off);
  }
  for (const int i : ilist_) first_[i] = neigh_.data + off_[i];
  // a list that shrank (atoms removed, h smaller) gives back the pages it no longer writes
  neigh_.release_after(npairs_ + 8);
  release_scratch();
}

void PairList::release_scratch()
{
  auto rel = [](auto &v) {
    if (v.capacity()) release_pages(v.data(), v.data() + v.capacity());
  };
  rel(key_), rel(key2_), rel(ckey_), rel(idx_), rel(idx2_), rel(flag_), rel(cstart_), rel(rowfirst_);
  rel(pos_), rel(hq_), rel(off_);
}

void PairList::Entries::fit(std::size_t n)
{
  if (n <= cap) return;
  void *p = std::realloc(data, n * sizeof(int));    // large blocks: mremap, no copy
  if (!p) throw std::bad_alloc();
  data = static_cast<int *>(p);
  cap = n;
}

void PairList::Entries::release_after(std::size_t n)
{
  if (n < cap) release_pages(data + n, data + cap);
}

double PairList::bytes() const
{
  // what is held between builds (the scratch's pages are given back after each)
  return double(ilist_.capacity() + numneigh_.capacity() + npairs_) * sizeof(int) +
      double(first_.capacity()) * sizeof(int *);
}

}    // namespace PyroSPH
