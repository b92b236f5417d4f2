#include "processing/fusion/label_index.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "processing/core/voxel_key.h"
#include "processing/core/voxel_map.h"

namespace hazmap::fusion {
namespace {

constexpr uint64_t kAxisMask = 0x1FFFFF;
constexpr int kLevelBits[] = {3, 5, 7};  // voxel-key bits below each level's nodes

uint64_t Axis(uint64_t key, int a) { return (key >> (21 * a)) & kAxisMask; }

// The packed key's raw (offset) components shifted right by `level_bits`:
// a node's cell at that level, packed the same way.
uint64_t NodeKey(uint64_t key, int level_bits) {
  return (Axis(key, 0) >> level_bits) | ((Axis(key, 1) >> level_bits) << 21) |
         ((Axis(key, 2) >> level_bits) << 42);
}

// The box spanned by the centres of the voxels of a node (raw cell `node` at
// `level_bits`).
AxisAlignedBox CentreBox(uint64_t node, int level_bits, double voxel_m) {
  Eigen::Vector3d lo, hi;
  for (int a = 0; a < 3; ++a) {
    const int64_t raw = int64_t(Axis(node, a)) << level_bits;
    const double first = double(raw - kVoxelKeyHalf) + 0.5;
    lo[a] = first * voxel_m;
    hi[a] = (first + double((int64_t{1} << level_bits) - 1)) * voxel_m;
  }
  return {lo, hi};
}

// A convex region holds a box when it holds its 8 corners.
bool Holds(const Region& region, const AxisAlignedBox& box) {
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d p((c & 1) ? box.max_m.x() : box.min_m.x(),
                            (c & 2) ? box.max_m.y() : box.min_m.y(),
                            (c & 4) ? box.max_m.z() : box.min_m.z());
    if (!region.Contains(p)) return false;
  }
  return true;
}

// Raw key components [lo, hi] per axis of the voxels whose centres lie in
// `box` (the same centres Region::Contains accepts); false when there are none.
bool KeyRange(const AxisAlignedBox& box, double voxel_m, uint64_t lo[3], uint64_t hi[3]) {
  auto centre = [&](int64_t k) { return (double(k) + 0.5) * voxel_m; };
  for (int a = 0; a < 3; ++a) {
    const double lo_m = std::clamp(box.min_m[a], -1e9, 1e9),
                 hi_m = std::clamp(box.max_m[a], -1e9, 1e9);
    int64_t k_lo = int64_t(std::ceil(lo_m / voxel_m - 0.5));
    while (centre(k_lo - 1) >= lo_m) --k_lo;
    while (centre(k_lo) < lo_m) ++k_lo;
    int64_t k_hi = int64_t(std::floor(hi_m / voxel_m - 0.5));
    while (centre(k_hi + 1) <= hi_m) ++k_hi;
    while (centre(k_hi) > hi_m) --k_hi;
    k_lo = std::max<int64_t>(k_lo + kVoxelKeyHalf, 0);
    k_hi = std::min<int64_t>(k_hi + kVoxelKeyHalf, 2 * kVoxelKeyHalf - 1);
    if (k_lo > k_hi) return false;
    lo[a] = uint64_t(k_lo);
    hi[a] = uint64_t(k_hi);
  }
  return true;
}

template <typename Hist>
void AddTo(Hist& out, const Hist& in) {
  out.instance = in.instance;
  out.label = in.label;
  out.voxels += in.voxels;
  out.points += in.points;
  out.confidence_sum += in.confidence_sum;
}

uint64_t EntryKey(uint32_t instance, uint16_t label) { return (uint64_t(instance) << 16) | label; }

// Per-query sums per (instance, class): a box meets a few hundred of them and
// adds to them thousands of times. Keys stay below 2^48, never VoxelMap's
// empty key.
template <typename Hist>
class EntryTable {
 public:
  void Add(const Hist& h) { AddTo(sums_[EntryKey(h.instance, h.label)], h); }
  // The entries, ascending (instance, class).
  std::vector<Hist> Sorted() const {
    std::vector<Hist> out(sums_.values().begin(), sums_.values().end());
    std::sort(out.begin(), out.end(), [](const Hist& a, const Hist& b) {
      return EntryKey(a.instance, a.label) < EntryKey(b.instance, b.label);
    });
    return out;
  }

 private:
  VoxelMap<Hist> sums_;
};

// The 512-bit set of a block's local positions (x | y << 3 | z << 6) whose
// raw components lie in [lo, hi]; `first` is the block's first raw component.
void BlockMask(const uint64_t first[3], const uint64_t lo[3], const uint64_t hi[3],
               uint64_t mask[8]) {
  int l[3], h[3];
  for (int a = 0; a < 3; ++a) {
    l[a] = int(std::max(lo[a], first[a]) - first[a]);
    h[a] = int(std::min(hi[a], first[a] + 7) - first[a]);
  }
  const uint64_t x_bits = ((uint64_t{1} << (h[0] - l[0] + 1)) - 1) << l[0];
  uint64_t row = 0;
  for (int y = l[1]; y <= h[1]; ++y) row |= x_bits << (8 * y);
  for (int z = 0; z < 8; ++z) mask[z] = (z >= l[2] && z <= h[2]) ? row : 0;
}

}  // namespace

LabelIndex::LabelIndex(std::shared_ptr<const LabelMap> map) : map_(std::move(map)) {
  const std::vector<LabelVoxel>& voxels = map_->voxels;
  std::vector<std::pair<uint64_t, uint32_t>> sorted;  // (block key, voxel) in tree order
  for (uint32_t i = 0; i < voxels.size(); ++i)
    if (voxels[i].label != 0) sorted.emplace_back(NodeKey(voxels[i].key, kLevelBits[0]), i);
  // Top nodes, then each level down: every node's children contiguous.
  auto tree_order = [](uint64_t block) {
    return std::tuple(NodeKey(block, kLevelBits[2] - kLevelBits[0]),
                      NodeKey(block, kLevelBits[1] - kLevelBits[0]), block);
  };
  std::sort(sorted.begin(), sorted.end(), [&](const auto& a, const auto& b) {
    const auto ta = tree_order(a.first), tb = tree_order(b.first);
    return ta != tb ? ta < tb : a.second < b.second;
  });
  order_.reserve(sorted.size());
  cells_.reserve(sorted.size());
  for (const auto& [block, i] : sorted) order_.push_back(i);

  std::map<std::pair<uint32_t, uint16_t>, Hist> acc;
  auto flush = [&](Node& node) {
    node.hist_begin = uint32_t(hist_.size());
    for (const auto& [k, h] : acc) hist_.push_back(h);
    node.hist_end = uint32_t(hist_.size());
    acc.clear();
  };
  for (uint32_t i = 0; i < sorted.size();) {
    Node block{sorted[i].first, i, i, 0, 0};
    while (block.end < sorted.size() && sorted[block.end].first == block.key) {
      const LabelVoxel& v = voxels[sorted[block.end].second];
      AddTo(acc[{v.instance, v.label}], Hist{v.instance, v.label, 1, v.label_points,
                                             double(v.confidence) * double(v.label_points)});
      ++block.end;
    }
    flush(block);
    max_block_entries_ = std::max(max_block_entries_, block.hist_end - block.hist_begin);
    for (uint32_t o = block.begin; o < block.end; ++o) {
      const LabelVoxel& v = voxels[order_[o]];
      const auto entry = std::lower_bound(
          hist_.begin() + block.hist_begin, hist_.begin() + block.hist_end,
          EntryKey(v.instance, v.label),
          [](const Hist& h, uint64_t key) { return EntryKey(h.instance, h.label) < key; });
      cells_.push_back(
          {uint16_t((Axis(v.key, 0) & 7) | (Axis(v.key, 1) & 7) << 3 | (Axis(v.key, 2) & 7) << 6),
           uint16_t(entry - (hist_.begin() + block.hist_begin)), v.label_points,
           v.confidence * float(v.label_points)});
    }
    levels_[0].push_back(block);
    i = block.end;
  }
  for (int level = 1; level < kLevels; ++level) {
    const std::vector<Node>& below = levels_[level - 1];
    const int shift = kLevelBits[level] - kLevelBits[level - 1];
    for (uint32_t b = 0; b < below.size();) {
      Node node{NodeKey(below[b].key, shift), b, b, 0, 0};
      while (node.end < below.size() && NodeKey(below[node.end].key, shift) == node.key) {
        for (uint32_t h = below[node.end].hist_begin; h < below[node.end].hist_end; ++h)
          AddTo(acc[{hist_[h].instance, hist_[h].label}], hist_[h]);
        ++node.end;
      }
      flush(node);
      levels_[level].push_back(node);
      b = node.end;
    }
  }
  for (uint32_t t = 0; t < levels_[kLevels - 1].size(); ++t)
    top_of_key_[levels_[kLevels - 1][t].key] = t;
}

LabelQueryResult LabelIndex::Query(const Region& region, const LabelQueryOptions& options) const {
  LabelQueryResult out;
  const std::vector<LabelVoxel>& voxels = map_->voxels;
  const double voxel_m = map_->voxel_m;
  // Raw key range of the voxels that can be inside: exactly those for an
  // axis-aligned box, a superset (the bounds') otherwise.
  const AxisAlignedBox* aabb = region.axis_aligned();
  uint64_t lo[3], hi[3];
  if (!KeyRange(aabb ? *aabb : region.Bounds(), voxel_m, lo, hi)) return out;

  auto wanted = [&](uint16_t label) {
    return options.classes.empty() || std::find(options.classes.begin(), options.classes.end(),
                                                label) != options.classes.end();
  };
  EntryTable<Hist> acc;
  auto add_hist = [&](const Node& node) {
    ++out.nodes_aggregated;
    for (uint32_t h = node.hist_begin; h < node.hist_end; ++h)
      if (wanted(hist_[h].label)) acc.Add(hist_[h]);
  };
  auto list = [&](uint32_t voxel) {
    if (out.voxels.size() < options.max_voxels)
      out.voxels.push_back(voxel);
    else
      out.voxels_truncated = true;
  };
  // Every voxel under a node: the blocks below it, then their cells.
  auto list_node = [&](int level, const Node& node, auto&& self) -> void {
    if (options.max_voxels == 0) return;
    if (level > 0) {
      for (uint32_t c = node.begin; c < node.end; ++c) self(level - 1, levels_[level - 1][c], self);
      return;
    }
    for (uint32_t o = node.begin; o < node.end; ++o)
      if (wanted(hist_[node.hist_begin + cells_[o].entry].label)) list(order_[o]);
  };
  std::vector<Hist> scratch(max_block_entries_);
  // A border block: sums per entry of the block's histogram over the cells
  // inside, without branches in the common case (a box, no listing).
  auto test_block = [&](const Node& block) {
    const uint32_t entries = block.hist_end - block.hist_begin;
    for (uint32_t e = 0; e < entries; ++e) scratch[e] = Hist{0, 0, 0, 0, 0.0};
    out.voxels_tested += block.end - block.begin;
    if (aabb) {
      uint64_t first[3], mask[8];
      for (int a = 0; a < 3; ++a) first[a] = Axis(block.key, a) << kLevelBits[0];
      BlockMask(first, lo, hi, mask);
      for (uint32_t o = block.begin; o < block.end; ++o) {
        const Cell& c = cells_[o];
        const uint64_t in = (mask[c.local >> 6] >> (c.local & 63)) & 1;
        Hist& s = scratch[c.entry];
        s.voxels += uint32_t(in);
        s.points += in * c.points;
        s.confidence_sum += in ? double(c.confidence_points) : 0.0;
        if (in && options.max_voxels > 0 && wanted(hist_[block.hist_begin + c.entry].label))
          list(order_[o]);
      }
    } else {
      for (uint32_t o = block.begin; o < block.end; ++o) {
        const Cell& c = cells_[o];
        if (!region.Contains(map_->Center(voxels[order_[o]]))) continue;
        Hist& s = scratch[c.entry];
        ++s.voxels;
        s.points += c.points;
        s.confidence_sum += double(c.confidence_points);
        if (options.max_voxels > 0 && wanted(hist_[block.hist_begin + c.entry].label))
          list(order_[o]);
      }
    }
    for (uint32_t e = 0; e < entries; ++e) {
      const Hist& h = hist_[block.hist_begin + e];
      if (scratch[e].voxels == 0 || !wanted(h.label)) continue;
      scratch[e].instance = h.instance;
      scratch[e].label = h.label;
      acc.Add(scratch[e]);
    }
  };
  auto visit = [&](int level, const Node& node, auto&& self) -> void {
    const int bits = kLevelBits[level];
    bool holds = true;
    for (int a = 0; a < 3; ++a) {
      const uint64_t first = Axis(node.key, a) << bits, last = first + (uint64_t{1} << bits) - 1;
      if (last < lo[a] || first > hi[a]) return;
      holds = holds && first >= lo[a] && last <= hi[a];
    }
    if (holds && !aabb) holds = Holds(region, CentreBox(node.key, bits, voxel_m));
    if (holds) {
      add_hist(node);
      list_node(level, node, list_node);
    } else if (level == 0) {
      test_block(node);
    } else {
      for (uint32_t c = node.begin; c < node.end; ++c) self(level - 1, levels_[level - 1][c], self);
    }
  };

  // Top-level cells meeting the key range, or all top nodes when the region
  // is larger than the map.
  const std::vector<Node>& tops = levels_[kLevels - 1];
  const int top_bits = kLevelBits[kLevels - 1];
  uint64_t cells = 1;
  for (int a = 0; a < 3; ++a) cells *= (hi[a] >> top_bits) - (lo[a] >> top_bits) + 1;
  if (cells <= tops.size()) {
    for (uint64_t z = lo[2] >> top_bits; z <= hi[2] >> top_bits; ++z)
      for (uint64_t y = lo[1] >> top_bits; y <= hi[1] >> top_bits; ++y)
        for (uint64_t x = lo[0] >> top_bits; x <= hi[0] >> top_bits; ++x) {
          const auto it = top_of_key_.find(x | (y << 21) | (z << 42));
          if (it != top_of_key_.end()) visit(kLevels - 1, tops[it->second], visit);
        }
  } else {
    for (const Node& top : tops) visit(kLevels - 1, top, visit);
  }

  std::map<uint16_t, LabelCount> classes;
  for (const Hist& h : acc.Sorted()) {
    out.instances.push_back({h.label, h.instance, h.voxels, h.points,
                             h.points > 0 ? h.confidence_sum / double(h.points) : 0.0});
    LabelCount& total = classes[h.label];
    total.label = h.label;
    total.voxels += h.voxels;
    total.points += h.points;
    total.confidence += h.confidence_sum;
  }
  // Instance 0 (voxels outside any instance) after the real ones.
  std::stable_partition(out.instances.begin(), out.instances.end(),
                        [](const LabelCount& c) { return c.instance != 0; });
  for (auto& [label, c] : classes) {
    if (c.points > 0) c.confidence /= double(c.points);
    out.classes.push_back(c);
  }
  std::sort(out.voxels.begin(), out.voxels.end());
  return out;
}

}  // namespace hazmap::fusion
