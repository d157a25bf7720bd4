// pyrotsph: the pair forces of one evaluation, kept for the compatible-energy kick.
// Stored in blocks of a fixed size that are kept from one evaluation to the next, so the store
// grows by one block at a time and holds at most one block it does not use. A std::vector grown
// by push_back doubles instead: it held up to 2x the forces, and 3x while it regrew.
#ifndef PYROTSPH_PAIR_FORCES_H
#define PYROTSPH_PAIR_FORCES_H

#include <cstddef>
#include <memory>
#include <vector>

namespace PyroSPH {

class PairForces {
 public:
  static constexpr std::size_t BLOCK = 1 << 15;    // pairs per block (3 doubles each: 768 KiB)

  // start writing from the first pair (the blocks stay allocated)
  void rewind()
  {
    blk_ = 0;
    w_ = wend_ = nullptr;
  }
  // room for the next pair's 3 force components, in order
  double *push()
  {
    if (w_ == wend_) next_block();
    double *p = w_;
    w_ += 3;
    return p;
  }
  std::size_t bytes() const { return blocks_.size() * BLOCK * 3 * sizeof(double); }

  // reads the pairs back in the order they were pushed
  class Reader {
   public:
    explicit Reader(const PairForces &s) : s_(s) {}
    const double *next()
    {
      if (r_ == rend_) {
        r_ = s_.blocks_[blk_++].get();
        rend_ = r_ + 3 * BLOCK;
      }
      const double *p = r_;
      r_ += 3;
      return p;
    }

   private:
    const PairForces &s_;
    std::size_t blk_ = 0;
    const double *r_ = nullptr, *rend_ = nullptr;
  };

 private:
  void next_block()
  {
    if (blk_ == blocks_.size()) blocks_.emplace_back(new double[3 * BLOCK]);
    w_ = blocks_[blk_++].get();
    wend_ = w_ + 3 * BLOCK;
  }
  std::vector<std::unique_ptr<double[]>> blocks_;
  std::size_t blk_ = 0;
  double *w_ = nullptr, *wend_ = nullptr;
};

}    // namespace PyroSPH
#endif
