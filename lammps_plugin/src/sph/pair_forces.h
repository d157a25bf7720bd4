// pyrotsph: the pair forces of one evaluation, kept for the compatible-energy kick, in single
// precision (12 B a pair instead of 24: they are the largest array of an SPH run). The force loop
// applies the same rounded values to the momenta, so the kick's energy stays exactly compatible.
// Stored in blocks of a fixed size that are kept from one evaluation to the next, so the store
// grows by one block at a time and holds at most one block it does not use. A std::vector grown
// by push_back doubles instead: it held up to 2x the forces, and 3x while it regrew.
#ifndef PYROTSPH_PAIR_FORCES_H
#define PYROTSPH_PAIR_FORCES_H

#include <cstddef>
#include <memory>
#include <vector>

namespace PyroSPH {

// x rounded to the float that is stored in *slot, returned as the double the kick will read.
// GCC before 13 keeps floats in double precision where it likes in C++ (excess precision
// "fast", its only mode there): its vectoriser once applied the unrounded force to the momenta
// and stored the rounded one, which broke the energy's compatibility by 1e-8 of a pair's work.
// The empty asm makes the compiler use the rounded float itself.
inline double store_rounded(double x, float *slot)
{
  float r = (float) x;
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
  asm("" : "+x"(r));
#elif defined(__GNUC__) && defined(__aarch64__)
  asm("" : "+w"(r));
#else
  volatile float v = r;
  r = v;
#endif
  *slot = r;
  return r;
}

class PairForces {
 public:
  static constexpr std::size_t BLOCK = 1 << 15;    // pairs per block (3 floats each: 384 KiB)

  // start writing from the first pair (the blocks stay allocated)
  void rewind()
  {
    blk_ = 0;
    w_ = wend_ = nullptr;
  }
  // room for the next pair's 3 force components, in order
  float *push()
  {
    if (w_ == wend_) next_block();
    float *p = w_;
    w_ += 3;
    return p;
  }
  std::size_t bytes() const { return blocks_.size() * BLOCK * 3 * sizeof(float); }

  // reads the pairs back in the order they were pushed
  class Reader {
   public:
    explicit Reader(const PairForces &s) : s_(s) {}
    const float *next()
    {
      if (r_ == rend_) {
        r_ = s_.blocks_[blk_++].get();
        rend_ = r_ + 3 * BLOCK;
      }
      const float *p = r_;
      r_ += 3;
      return p;
    }

   private:
    const PairForces &s_;
    std::size_t blk_ = 0;
    const float *r_ = nullptr, *rend_ = nullptr;
  };

 private:
  void next_block()
  {
    if (blk_ == blocks_.size()) blocks_.emplace_back(new float[3 * BLOCK]);
    w_ = blocks_[blk_++].get();
    wend_ = w_ + 3 * BLOCK;
  }
  std::vector<std::unique_ptr<float[]>> blocks_;
  std::size_t blk_ = 0;
  float *w_ = nullptr, *wend_ = nullptr;
};

}    // namespace PyroSPH
#endif
