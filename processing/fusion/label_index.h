// "Which classes are in this region": per-class and per-instance counts of a
// LabelMap's labelled voxels in a box, aggregated per tree node. Blocks of 8^3
// voxels (0.4 m at 5 cm) and two coarser levels of 4^3 nodes carry
// histograms; nodes wholly inside the region add their histogram, only the
// border blocks' voxels are tested one by one, from a compact copy.
// Immutable after construction; Query is safe from many threads.
#pragma once

#include <cstdint>
#include <memory>
#include <unordered_map>
#include <vector>

#include "processing/core/region.h"
#include "processing/fusion/label_map.h"

namespace hazmap::fusion {

struct LabelQueryOptions {
  std::vector<uint16_t> classes;  // only these; empty = all
  uint64_t max_voxels = 0;        // labelled voxels to list (0 = counts only)
};

struct LabelCount {
  uint16_t label = 0;
  uint32_t instance = 0;  // 0 in class totals, and for voxels outside any instance
  uint64_t voxels = 0;
  uint64_t points = 0;    // points of the class in those voxels
  double confidence = 0;  // their mean label confidence
};

struct LabelQueryResult {
  std::vector<LabelCount> classes;    // ascending label
  std::vector<LabelCount> instances;  // per (instance, label), ascending instance; instance 0 last
  std::vector<uint32_t> voxels;       // indices into map().voxels, ascending
  bool voxels_truncated = false;
  uint64_t nodes_aggregated = 0;  // blocks and super-blocks added whole
  uint64_t voxels_tested = 0;     // border voxels tested one by one
};

class LabelIndex {
 public:
  explicit LabelIndex(std::shared_ptr<const LabelMap> map);
  const LabelMap& map() const { return *map_; }
  // Voxels count when their centre lies in the region.
  LabelQueryResult Query(const Region& region, const LabelQueryOptions& options) const;

 private:
  static constexpr int kLevels = 3;  // blocks of 8^3 voxels, 4^3 blocks, 4^3 of those
  struct Hist {
    uint32_t instance;
    uint16_t label;
    uint32_t voxels;
    uint64_t points;
    double confidence_sum;  // points-weighted
  };
  // A labelled voxel in its block: position x | y << 3 | z << 6 in the block,
  // the index of its (instance, class) in the block's histogram, its counts.
  struct Cell {
    uint16_t local;
    uint16_t entry;
    uint32_t points;
    float confidence_points;
  };
  struct Node {
    uint64_t key;                   // NodeKey of the node's cell at its level
    uint32_t begin, end;            // children: nodes one level down, or cells_ for blocks
    uint32_t hist_begin, hist_end;  // into hist_, ascending (instance, class)
  };
  std::shared_ptr<const LabelMap> map_;
  std::vector<uint32_t> order_;  // labelled voxels grouped by block: indices into map().voxels
  std::vector<Cell> cells_;      // the same voxels, compact
  std::vector<Node> levels_[kLevels];
  std::vector<Hist> hist_;
  std::unordered_map<uint64_t, uint32_t> top_of_key_;
  uint32_t max_block_entries_ = 0;
};

}  // namespace hazmap::fusion
