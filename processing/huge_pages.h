// Large scratch arrays on transparent huge pages. Touching fresh memory for
// the first time costs a page fault per 4 KB; on the virtual machines hazmap
// runs on that is ~3 ms per MB (a 64 MB array: 0.20 s), with 2 MB pages
// 0.01-0.09 s. The neighbour indexes and the denoiser allocate tens of MB per
// call, so this is a fifth of their time. Their elements are not zeroed
// either: see construct() below.
#pragma once

#include <sys/mman.h>

#include <cstddef>
#include <cstdlib>
#include <new>
#include <utility>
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
  // Elements are default-initialised, not zeroed: the arrays are scratch
  // that is written before it is read, and zeroing tens of MB is a pass of
  // its own.
  template <typename U, typename... Args>
  void construct(U* p, Args&&... args) {
    if constexpr (sizeof...(Args) == 0)
      ::new (static_cast<void*>(p)) U;
    else
      ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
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
