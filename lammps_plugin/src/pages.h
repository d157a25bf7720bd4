// pyrotsph: give memory pages back to the system without freeing the block that holds them.
#ifndef PYROTSPH_PAGES_H
#define PYROTSPH_PAGES_H

#include <cstdint>
#include <sys/mman.h>
#include <unistd.h>

namespace PyroSPH {

// madvise(MADV_DONTNEED) the whole pages within [begin, end), the bytes of one allocation whose
// contents there are dead: they take no memory until written again, and then read as zeros.
inline void release_pages(void *begin, void *end)
{
  static const std::uintptr_t page = static_cast<std::uintptr_t>(sysconf(_SC_PAGESIZE));
  const std::uintptr_t a = (reinterpret_cast<std::uintptr_t>(begin) + page - 1) & ~(page - 1);
  const std::uintptr_t b = reinterpret_cast<std::uintptr_t>(end) & ~(page - 1);
  if (b > a) madvise(reinterpret_cast<void *>(a), b - a, MADV_DONTNEED);
}

}    // namespace PyroSPH
#endif
