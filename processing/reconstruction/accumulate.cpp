#include "processing/reconstruction/accumulate.h"

#include "processing/core/voxel_key.h"

#include <sys/mman.h>
#include <algorithm>

#include <bit>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <new>
#include <string>
#include <vector>

namespace hazmap::reconstruction {
namespace {

// One voxel's sums, relative to the voxel's low corner so that float keeps
// sub-micrometre precision anywhere in the key range.
struct Slot {
  uint64_t key = kEmpty;
  float dx = 0, dy = 0, dz = 0, intensity = 0;
  uint32_t count = 0;
  static constexpr uint64_t kEmpty = ~uint64_t{0};  // no packed key is all ones
};

// Slots in memory the kernel may back with 2 MiB pages: a ship's table is
// gigabytes, and 4 KiB pages make its first touch and its TLB misses the cost.
class SlotArray {
 public:
  SlotArray() = default;
  explicit SlotArray(size_t n) : size_(n) {
    constexpr size_t kHuge = size_t{2} << 20;
    const size_t bytes = (n * sizeof(Slot) + kHuge - 1) / kHuge * kHuge;
    data_ = static_cast<Slot*>(std::aligned_alloc(kHuge, bytes));
    if (!data_) throw std::bad_alloc();
    madvise(data_, bytes, MADV_HUGEPAGE);  // advice only: fine if refused
    std::uninitialized_fill_n(data_, n, Slot{});
  }
  SlotArray(SlotArray&& o) noexcept { swap(o); }
  SlotArray& operator=(SlotArray&& o) noexcept {
    swap(o);
    return *this;
  }
  ~SlotArray() { std::free(data_); }
  void swap(SlotArray& o) noexcept {
    std::swap(data_, o.data_);
    std::swap(size_, o.size_);
  }
  size_t size() const { return size_; }
  Slot& operator[](size_t i) { return data_[i]; }
  const Slot& operator[](size_t i) const { return data_[i]; }
  const Slot* begin() const { return data_; }
  const Slot* end() const { return data_ + size_; }

 private:
  Slot* data_ = nullptr;
  size_t size_ = 0;
};

// Open addressing with linear probing, at most half full: one cache line per
// lookup instead of a node chain and a malloc per voxel (tens of millions of
// voxels on a ship).
class VoxelTable {
 public:
  size_t size() const { return size_; }
  // Room for `more` new voxels without moving slots.
  void Reserve(size_t more) {
    if (2 * (size_ + more) <= slots_.size()) return;
    size_t capacity = std::max<size_t>(1024, slots_.size());
    while (2 * (size_ + more) > capacity) capacity *= 2;
    SlotArray old(capacity);
    old.swap(slots_);
    shift_ = 64 - std::countr_zero(capacity);
    for (const Slot& s : old)
      if (s.key != Slot::kEmpty) slots_[Probe(s.key)] = s;
  }
  size_t Home(uint64_t key) const { return size_t((key * 0x9E3779B97F4A7C15ull) >> shift_); }
  const Slot* HomeSlot(uint64_t key) const { return &slots_[Home(key)]; }
  // The key's slot, claimed if new. Reserve() first.
  Slot& Find(uint64_t key) {
    const size_t i = Probe(key);
    if (slots_[i].key == Slot::kEmpty) {
      slots_[i].key = key;
      ++size_;
    }
    return slots_[i];
  }
  const SlotArray& slots() const { return slots_; }

 private:
  size_t Probe(uint64_t key) const {
    const size_t mask = slots_.size() - 1;
    size_t i = Home(key);
    while (slots_[i].key != key && slots_[i].key != Slot::kEmpty) i = (i + 1) & mask;
    return i;
  }
  SlotArray slots_;
  size_t size_ = 0;
  int shift_ = 64;
};

}  // namespace

struct VoxelAccumulator::Impl {
  AccumulateOptions options;
  VoxelTable voxels;
  uint64_t points_added = 0;
  bool all_have_intensity = true;
  bool any_frame = false;
  struct Pending {
    uint64_t key;
    float dx, dy, dz, intensity;
  };
  std::vector<Pending> pending;  // one frame's points, keyed
};

VoxelAccumulator::VoxelAccumulator(const AccumulateOptions& options)
    : impl_(std::make_unique<Impl>()) {
  impl_->options = options;
}
VoxelAccumulator::~VoxelAccumulator() = default;
VoxelAccumulator::VoxelAccumulator(VoxelAccumulator&&) noexcept = default;
VoxelAccumulator& VoxelAccumulator::operator=(VoxelAccumulator&&) noexcept = default;

Status AccumulateOptions::Validate() const {
  const AccumulateOptions& o = *this;
  if (!(o.voxel_size_m > 0) || !std::isfinite(o.voxel_size_m)) {
    return InvalidArgument("voxel_size_m must be a positive number, got " +
                           std::to_string(o.voxel_size_m));
  }
  if (!(o.min_range_m >= 0) || !(o.max_range_m > o.min_range_m)) {
    return InvalidArgument("need 0 <= min_range_m < max_range_m, got " +
                           std::to_string(o.min_range_m) + " and " + std::to_string(o.max_range_m));
  }
  return Status::Ok();
}

Status VoxelAccumulator::Add(const PointCloud& frame, const Eigen::Isometry3d& T_world_lidar) {
  Impl& s = *impl_;
  const double inv = 1.0 / s.options.voxel_size_m;
  const double min_r2 = s.options.min_range_m * s.options.min_range_m;
  const double max_r2 = s.options.max_range_m * s.options.max_range_m;
  const bool has_i = frame.has_intensity();
  s.all_have_intensity = s.all_have_intensity && has_i;
  s.any_frame = true;
  s.pending.clear();
  for (size_t i = 0; i < frame.size(); ++i) {
    const Eigen::Vector3d p_lidar = frame.xyz_m[i].cast<double>();
    if (!p_lidar.allFinite()) continue;
    const double r2 = p_lidar.squaredNorm();
    if (r2 < min_r2 || r2 > max_r2) continue;
    const Eigen::Vector3d p = T_world_lidar * p_lidar;
    int64_t k[3];
    for (int a = 0; a < 3; ++a) {
      k[a] = static_cast<int64_t>(std::floor(p[a] * inv));
      if (!InVoxelKeyRange(k[a])) {
        return OutOfRange("point (" + std::to_string(p.x()) + ", " + std::to_string(p.y()) + ", " +
                          std::to_string(p.z()) + ") is outside the accumulator's key range");
      }
    }
    const double v = s.options.voxel_size_m;
    s.pending.push_back({PackVoxelKey(k[0], k[1], k[2]), float(p.x() - double(k[0]) * v),
                         float(p.y() - double(k[1]) * v), float(p.z() - double(k[2]) * v),
                         has_i ? frame.intensity[i] : 0.f});
  }
  // Merge in point order (deterministic sums), fetching slots a few points ahead.
  s.voxels.Reserve(s.pending.size());
  constexpr size_t kAhead = 8;
  for (size_t i = 0; i < s.pending.size(); ++i) {
    if (i + kAhead < s.pending.size())
      __builtin_prefetch(s.voxels.HomeSlot(s.pending[i + kAhead].key), 1);
    const Impl::Pending& q = s.pending[i];
    Slot& slot = s.voxels.Find(q.key);
    slot.dx += q.dx;
    slot.dy += q.dy;
    slot.dz += q.dz;
    slot.intensity += q.intensity;
    ++slot.count;
  }
  s.points_added += s.pending.size();
  return Status::Ok();
}

size_t VoxelAccumulator::voxel_count() const { return impl_->voxels.size(); }
uint64_t VoxelAccumulator::points_added() const { return impl_->points_added; }

PointCloud VoxelAccumulator::Extract() const {
  const Impl& s = *impl_;
  std::vector<const Slot*> ordered;
  ordered.reserve(s.voxels.size());
  for (const Slot& slot : s.voxels.slots())
    if (slot.key != Slot::kEmpty) ordered.push_back(&slot);
  std::sort(ordered.begin(), ordered.end(),
            [](const Slot* a, const Slot* b) { return a->key < b->key; });
  const bool intensity = s.any_frame && s.all_have_intensity;
  const double v = s.options.voxel_size_m;
  PointCloud out;
  out.xyz_m.reserve(ordered.size());
  if (intensity) out.intensity.reserve(ordered.size());
  out.count.reserve(ordered.size());
  for (const Slot* slot : ordered) {
    int64_t x, y, z;
    UnpackVoxelKey(slot->key, &x, &y, &z);
    out.count.push_back(slot->count);
    const double n = slot->count;
    out.xyz_m.emplace_back(static_cast<float>(double(x) * v + double(slot->dx) / n),
                           static_cast<float>(double(y) * v + double(slot->dy) / n),
                           static_cast<float>(double(z) * v + double(slot->dz) / n));
    if (intensity) out.intensity.push_back(static_cast<float>(double(slot->intensity) / n));
  }
  return out;
}

}  // namespace hazmap::reconstruction
