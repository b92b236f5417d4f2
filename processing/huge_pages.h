// Large scratch arrays on transparent huge pages. Touching fresh memory for
// the first time costs a page fault per 4 KB; on the virtual machines hazmap
// runs on that is ~3 ms per MB (a 64 MB array: 0.20 s), with 2 MB pages
// 0.01-0.09 s. The neighbour indexes and the denoiser allocate tens of MB per
// call, so this is a fifth of their time.
#pragma once

#include <sys/mman.h>

#include <cstddef>
#include <cstdlib>
#include <new>
#include <vector>

namespace hazmap {

template <typename T>
struct HugePageAllocator {
  using value_type = T;
  static constexpr size_t kHugePage = size_t{2} << 20;

  HugePageAllocator() = default;
  template <typename U>
  HugePageAllocator(const HugePageAllocator<U>&) {}

  T* allocate(size_t n) {
    const size_t bytes = n * sizeof(T);
    if (bytes < kHugePage) return static_cast<T*>(::operator new(bytes));
    const size_t rounded = (bytes + kHugePage - 1) / kHugePage * kHugePage;
    void* p = std::aligned_alloc(kHugePage, rounded);
    if (p == nullptr) throw std::bad_alloc();
    madvise(p, rounded, MADV_HUGEPAGE);  // a hint: without it, 4 KB pages as usual
    return static_cast<T*>(p);
  }
  void deallocate(T* p, size_t n) {
    if (n * sizeof(T) < kHugePage)
      ::operator delete(p);
    else
      std::free(p);
  }
};

template <typename T, typename U>
bool operator==(const HugePageAllocator<T>&, const HugePageAllocator<U>&) {
  return true;
}

template <typename T>
using HugePageVector = std::vector<T, HugePageAllocator<T>>;

}  // namespace hazmap
