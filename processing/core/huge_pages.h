// Large scratch arrays on transparent huge pages. Touching fresh memory for
// the first time costs a page fault per 4 KB; on the virtual machines hazmap
// runs on that is ~3 ms per MB (a 64 MB array: 0.20 s), with 2 MB pages
// 0.01-0.09 s. The neighbour indexes and the denoiser allocate tens of MB per
// call, so this is a fifth of their time. Their elements are not zeroed
// either: see construct() below. Freed blocks are kept for the next array of
// the same size (see AcquireHugeBlock): the stages of a job index the same
// points one after the other.
#pragma once

#include <cstddef>
#include <cstdlib>
#include <new>
#include <utility>
#include <vector>

namespace hazmap {

// A block of `bytes` (a multiple of 2 MB) aligned to 2 MB: one released
// earlier with the same size, else fresh memory advised onto huge pages.
// Thread-safe.
void* AcquireHugeBlock(size_t bytes);
// Keeps the block for reuse while the blocks kept total at most
// kKeptHugeBlockBytes, else frees it.
void ReleaseHugeBlock(void* block, size_t bytes);
// 512 MiB: a cell index's per-point arrays and sort scratch take 32 bytes a
// point (x, y, z, index; two 64-bit sort buffers), so this holds the outlier
// removal's two indexes for about 8 M points; beyond it, memory goes back to
// the system.
inline constexpr size_t kKeptHugeBlockBytes = size_t{512} << 20;
// The bytes kept now.
size_t KeptHugeBlockBytes();
// Gives every kept block back to the system: for a job to call once the
// stages that index points are done, so that later ones have the memory.
void FreeKeptHugeBlocks();

template <typename T>
struct HugePageAllocator {
  using value_type = T;
  static constexpr size_t kHugePage = size_t{2} << 20;
  // Arrays from this size on get a block of whole huge pages, at most four
  // times their size: a cell index's per-cell arrays (1.5 MB for 193 k
  // cells) faulted in 4 KB pages took a quarter of its build.
  static constexpr size_t kSmallest = kHugePage / 4;

  HugePageAllocator() = default;
  template <typename U>
  HugePageAllocator(const HugePageAllocator<U>&) {}

  T* allocate(size_t n) {
    const size_t bytes = n * sizeof(T);
    if (bytes < kSmallest) return static_cast<T*>(::operator new(bytes));
    return static_cast<T*>(AcquireHugeBlock(Rounded(bytes)));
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
    if (n * sizeof(T) < kSmallest)
      ::operator delete(p);
    else
      ReleaseHugeBlock(p, Rounded(n * sizeof(T)));
  }
  static size_t Rounded(size_t bytes) { return (bytes + kHugePage - 1) / kHugePage * kHugePage; }
};

template <typename T, typename U>
bool operator==(const HugePageAllocator<T>&, const HugePageAllocator<U>&) {
  return true;
}

template <typename T>
using HugePageVector = std::vector<T, HugePageAllocator<T>>;

}  // namespace hazmap
