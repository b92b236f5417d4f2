#include "processing/core/huge_pages.h"

#include <sys/mman.h>

#include <algorithm>
#include <cstdlib>
#include <mutex>
#include <new>
#include <utility>
#include <vector>

namespace hazmap {
namespace {

struct KeptBlocks {
  std::mutex mutex;
  std::vector<std::pair<size_t, void*>> blocks;  // size, block; the latest last
  size_t bytes = 0;
};

KeptBlocks& Kept() {
  static KeptBlocks* kept = new KeptBlocks;  // never destroyed: used until exit
  return *kept;
}

}  // namespace

void* AcquireHugeBlock(size_t bytes) {
  {
    KeptBlocks& kept = Kept();
    std::lock_guard<std::mutex> lock(kept.mutex);
    for (size_t i = kept.blocks.size(); i-- > 0;)
      if (kept.blocks[i].first == bytes) {
        void* block = kept.blocks[i].second;
        kept.blocks.erase(kept.blocks.begin() + std::ptrdiff_t(i));
        kept.bytes -= bytes;
        return block;
      }
  }
  void* block = std::aligned_alloc(HugePageAllocator<char>::kHugePage, bytes);
  if (block == nullptr) throw std::bad_alloc();
  madvise(block, bytes, MADV_HUGEPAGE);  // a hint: without it, 4 KB pages as usual
  return block;
}

size_t KeptHugeBlockBytes() {
  KeptBlocks& kept = Kept();
  std::lock_guard<std::mutex> lock(kept.mutex);
  return kept.bytes;
}

void FreeKeptHugeBlocks() {
  KeptBlocks& kept = Kept();
  std::lock_guard<std::mutex> lock(kept.mutex);
  for (const auto& [bytes, block] : kept.blocks) std::free(block);
  kept.blocks.clear();
  kept.bytes = 0;
}

void ReleaseHugeBlock(void* block, size_t bytes) {
  {
    KeptBlocks& kept = Kept();
    std::lock_guard<std::mutex> lock(kept.mutex);
    if (kept.bytes + bytes <= kKeptHugeBlockBytes) {
      kept.blocks.emplace_back(bytes, block);
      kept.bytes += bytes;
      return;
    }
  }
  std::free(block);
}

}  // namespace hazmap
