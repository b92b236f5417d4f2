#include "processing/label_index.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "processing/voxel_key.h"

namespace hazmap {
namespace {

constexpr uint64_t kAxisMask = 0x1FFFFF;

// The packed key's raw (offset) components shifted right by `level_bits`:
// a node's cell at that level, packed the same way.
uint64_t NodeKey(uint64_t key, int level_bits) {
  const uint64_t x = (key & kAxisMask) >> level_bits, y = ((key >> 21) & kAxisMask) >> level_bits,
                 z = ((key >> 42) & kAxisMask) >> level_bits;
  return x | (y << 21) | (z << 42);
}

// The box spanned by the centres of the voxels of a node (raw cell `node` at
// `level_bits`).
AxisAlignedBox CentreBox(uint64_t node, int level_bits, double voxel_m) {
  Eigen::Vector3d lo, hi;
  for (int a = 0; a < 3; ++a) {
    const int64_t raw = int64_t((node >> (21 * a)) & kAxisMask) << level_bits;
    const double first = double(raw - kVoxelKeyHalf) + 0.5;
    lo[a] = first * voxel_m;
    hi[a] = (first + double((int64_t{1} << level_bits) - 1)) * voxel_m;
  }
  return {lo, hi};
}

bool Overlaps(const AxisAlignedBox& a, const AxisAlignedBox& b) {
  return (a.min_m.array() <= b.max_m.array()).all() && (b.min_m.array() <= a.max_m.array()).all();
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

template <typename Hist>
void AddTo(Hist& out, const Hist& in) {
  out.instance = in.instance;
  out.label = in.label;
  out.voxels += in.voxels;
  out.points += in.points;
  out.confidence_sum += in.confidence_sum;
}

// Adds `in` to the accumulator's entry for its (instance, class).
template <typename Hist>
void Accumulate(std::map<std::pair<uint32_t, uint16_t>, Hist>& acc, const Hist& in) {
  AddTo(acc[{in.instance, in.label}], in);
}

template <typename Hist>
Hist OfVoxel(const LabelVoxel& v) {
  return {v.instance, v.label, 1, v.label_points, double(v.confidence) * double(v.label_points)};
}

constexpr int kBlockBits = 3;  // 8^3 voxels
constexpr int kSuperBits = 6;  // 8^3 blocks

}  // namespace

LabelIndex::LabelIndex(std::shared_ptr<const LabelMap> map) : map_(std::move(map)) {
  const std::vector<LabelVoxel>& voxels = map_->voxels;
  for (uint32_t i = 0; i < voxels.size(); ++i)
    if (voxels[i].label != 0) order_.push_back(i);
  auto block_of = [&](uint32_t i) { return NodeKey(voxels[i].key, kBlockBits); };
  // Super-blocks, then blocks, then voxels: each node's children contiguous.
  std::stable_sort(order_.begin(), order_.end(), [&](uint32_t a, uint32_t b) {
    const uint64_t sa = NodeKey(voxels[a].key, kSuperBits), sb = NodeKey(voxels[b].key, kSuperBits);
    if (sa != sb) return sa < sb;
    return block_of(a) < block_of(b);
  });
  std::map<std::pair<uint32_t, uint16_t>, Hist> acc;
  auto flush = [&](Node& node) {
    node.hist_begin = uint32_t(hist_.size());
    for (const auto& [k, h] : acc) hist_.push_back(h);
    node.hist_end = uint32_t(hist_.size());
    acc.clear();
  };
  for (uint32_t i = 0; i < order_.size();) {
    Node block{block_of(order_[i]), i, i, 0, 0};
    while (block.end < order_.size() && block_of(order_[block.end]) == block.key) {
      Accumulate(acc, OfVoxel<Hist>(voxels[order_[block.end]]));
      ++block.end;
    }
    flush(block);
    blocks_.push_back(block);
    i = block.end;
  }
  for (uint32_t b = 0; b < blocks_.size();) {
    const uint64_t key = NodeKey(voxels[order_[blocks_[b].begin]].key, kSuperBits);
    Node super{key, b, b, 0, 0};
    while (super.end < blocks_.size() &&
           NodeKey(voxels[order_[blocks_[super.end].begin]].key, kSuperBits) == key) {
      for (uint32_t h = blocks_[super.end].hist_begin; h < blocks_[super.end].hist_end; ++h)
        Accumulate(acc, hist_[h]);
      ++super.end;
    }
    flush(super);
    super_of_key_[key] = uint32_t(supers_.size());
    supers_.push_back(super);
    b = super.end;
  }
}

LabelQueryResult LabelIndex::Query(const Region& region, const LabelQueryOptions& options) const {
  LabelQueryResult out;
  const std::vector<LabelVoxel>& voxels = map_->voxels;
  const double voxel_m = map_->voxel_m;
  auto wanted = [&](uint16_t label) {
    return options.classes.empty() || std::find(options.classes.begin(), options.classes.end(),
                                                label) != options.classes.end();
  };
  std::map<std::pair<uint32_t, uint16_t>, Hist> acc;
  auto add_hist = [&](const Node& node) {
    ++out.nodes_aggregated;
    for (uint32_t h = node.hist_begin; h < node.hist_end; ++h)
      if (wanted(hist_[h].label)) Accumulate(acc, hist_[h]);
  };
  auto list = [&](uint32_t voxel) {
    if (out.voxels.size() < options.max_voxels)
      out.voxels.push_back(voxel);
    else if (options.max_voxels > 0)
      out.voxels_truncated = true;
  };
  auto list_node = [&](const Node& block) {
    if (options.max_voxels == 0) return;
    for (uint32_t o = block.begin; o < block.end; ++o)
      if (wanted(voxels[order_[o]].label)) list(order_[o]);
  };
  // An axis-aligned box holds the voxels whose raw key components lie in
  // [in_lo, in_hi]: the same centres Contains() accepts, tested on integers.
  const AxisAlignedBox* aabb = region.axis_aligned();
  uint64_t in_lo[3] = {0, 0, 0}, in_hi[3] = {0, 0, 0};
  bool empty_box = false;
  if (aabb) {
    auto centre = [&](int64_t k) { return (double(k) + 0.5) * voxel_m; };
    for (int a = 0; a < 3; ++a) {
      const double lo_m = std::clamp(aabb->min_m[a], -1e9, 1e9),
                   hi_m = std::clamp(aabb->max_m[a], -1e9, 1e9);
      int64_t k_lo = int64_t(std::ceil(lo_m / voxel_m - 0.5));
      while (centre(k_lo - 1) >= lo_m) --k_lo;
      while (centre(k_lo) < lo_m) ++k_lo;
      int64_t k_hi = int64_t(std::floor(hi_m / voxel_m - 0.5));
      while (centre(k_hi + 1) <= hi_m) ++k_hi;
      while (centre(k_hi) > hi_m) --k_hi;
      k_lo = std::max<int64_t>(k_lo + kVoxelKeyHalf, 0);
      k_hi = std::min<int64_t>(k_hi + kVoxelKeyHalf, 2 * kVoxelKeyHalf - 1);
      if (k_lo > k_hi) empty_box = true;
      in_lo[a] = uint64_t(std::max<int64_t>(k_lo, 0));
      in_hi[a] = uint64_t(std::max<int64_t>(k_hi, 0));
    }
  }
  auto inside = [&](const LabelVoxel& v) {
    if (!aabb) return region.Contains(map_->Center(v));
    for (int a = 0; a < 3; ++a) {
      const uint64_t c = (v.key >> (21 * a)) & kAxisMask;
      if (c < in_lo[a] || c > in_hi[a]) return false;
    }
    return !empty_box;
  };
  // Neighbouring voxels mostly share their (instance, class): remember the last entry.
  Hist* last = nullptr;
  auto test_block = [&](const Node& block) {
    for (uint32_t o = block.begin; o < block.end; ++o) {
      const LabelVoxel& v = voxels[order_[o]];
      ++out.voxels_tested;
      if (!wanted(v.label) || !inside(v)) continue;
      if (!last || last->instance != v.instance || last->label != v.label)
        last = &acc[{v.instance, v.label}];
      AddTo(*last, OfVoxel<Hist>(v));
      list(order_[o]);
    }
  };

  const AxisAlignedBox bounds = region.Bounds();
  // Super-block cells whose voxel centres can meet the bounds.
  int64_t lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    auto raw = [&](double m) {
      return std::clamp<int64_t>(int64_t(std::floor(m / voxel_m)) + kVoxelKeyHalf, 0,
                                 2 * kVoxelKeyHalf - 1);
    };
    lo[a] = raw(bounds.min_m[a]) >> kSuperBits;
    hi[a] = raw(bounds.max_m[a]) >> kSuperBits;
  }
  const uint64_t cells =
      uint64_t(hi[0] - lo[0] + 1) * uint64_t(hi[1] - lo[1] + 1) * uint64_t(hi[2] - lo[2] + 1);
  std::vector<uint32_t> touched;
  if (cells <= supers_.size()) {
    for (int64_t z = lo[2]; z <= hi[2]; ++z)
      for (int64_t y = lo[1]; y <= hi[1]; ++y)
        for (int64_t x = lo[0]; x <= hi[0]; ++x) {
          const auto it =
              super_of_key_.find(uint64_t(x) | (uint64_t(y) << 21) | (uint64_t(z) << 42));
          if (it != super_of_key_.end()) touched.push_back(it->second);
        }
  } else {  // a region larger than the map: walk the map instead
    for (uint32_t s = 0; s < supers_.size(); ++s) touched.push_back(s);
  }
  for (uint32_t s : touched) {
    const Node& super = supers_[s];
    const AxisAlignedBox sbox = CentreBox(super.key, kSuperBits, voxel_m);
    if (!Overlaps(sbox, bounds)) continue;
    if (Holds(region, sbox)) {
      add_hist(super);
      for (uint32_t b = super.begin; b < super.end; ++b) list_node(blocks_[b]);
      continue;
    }
    for (uint32_t b = super.begin; b < super.end; ++b) {
      const Node& block = blocks_[b];
      const AxisAlignedBox bbox = CentreBox(block.key, kBlockBits, voxel_m);
      if (!Overlaps(bbox, bounds)) continue;
      if (Holds(region, bbox)) {
        add_hist(block);
        list_node(block);
      } else {
        test_block(block);
      }
    }
  }

  std::map<uint16_t, LabelCount> classes;
  for (const auto& [key, h] : acc) {
    LabelCount c{h.label, h.instance, h.voxels, h.points,
                 h.points > 0 ? h.confidence_sum / double(h.points) : 0.0};
    out.instances.push_back(c);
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

}  // namespace hazmap
