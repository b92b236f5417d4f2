#include "processing/neighbours.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <optional>
#include <string>

#include "processing/voxel_key.h"

namespace hazmap {
namespace {

using Eigen::Vector3f;

constexpr double kMinCell = 0.01;  // m: the finest search cell

uint64_t HashSlot(uint64_t key, int shift) { return (key * 0x9E3779B97F4A7C15ull) >> shift; }

}  // namespace

PointBuckets::PointBuckets(const PointCloud& cloud, double cell) : cell_m(cell) {
  for (uint32_t i = 0; i < cloud.size(); ++i) cells[Key(cloud.xyz_m[i])].push_back(i);
  keys.reserve(cells.size());
  for (const auto& [k, v] : cells) keys.push_back(k);
  std::sort(keys.begin(), keys.end());
}

uint64_t PointBuckets::Key(const Vector3f& p) const {
  return PackVoxelKey(int64_t(std::floor(p.x() / cell_m)), int64_t(std::floor(p.y() / cell_m)),
                      int64_t(std::floor(p.z() / cell_m)));
}

const std::vector<uint32_t>* PointBuckets::Find(int64_t x, int64_t y, int64_t z) const {
  auto it = cells.find(PackVoxelKey(x, y, z));
  return it == cells.end() ? nullptr : &it->second;
}

CellIndex::CellIndex(std::span<const Vector3f> xyz, double cell) : cell_m_(cell) {
  const size_t n = xyz.size();
  std::vector<std::pair<uint64_t, uint32_t>> order(n);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 14), [&](const auto& r) {
    for (size_t i = r.begin(); i != r.end(); ++i) order[i] = {KeyOf(xyz[i]), uint32_t(i)};
  });
  tbb::parallel_sort(order.begin(), order.end());
  x_.resize(n), y_.resize(n), z_.resize(n), index_.resize(n);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 14), [&](const auto& r) {
    for (size_t s = r.begin(); s != r.end(); ++s) {
      const Vector3f& p = xyz[order[s].second];
      x_[s] = p.x(), y_[s] = p.y(), z_[s] = p.z(), index_[s] = order[s].second;
    }
  });
  for (size_t s = 0; s < n; ++s)
    if (s == 0 || order[s].first != order[s - 1].first) {
      keys_.push_back(order[s].first);
      start_.push_back(uint32_t(s));
    }
  start_.push_back(uint32_t(n));
  int bits = 4;
  while ((size_t{1} << bits) < 2 * keys_.size()) ++bits;
  table_shift_ = 64 - bits;
  table_.assign(size_t{1} << bits, Slot{0, -1});
  const size_t mask = table_.size() - 1;
  for (size_t c = 0; c < keys_.size(); ++c) {
    size_t h = HashSlot(keys_[c], table_shift_);
    while (table_[h].cell >= 0) h = (h + 1) & mask;
    table_[h] = {keys_[c], int64_t(c)};
  }
}

uint64_t CellIndex::KeyOf(const Vector3f& p) const { return VoxelKeyOf(p, cell_m_); }

int64_t CellIndex::Find(uint64_t key) const {
  const size_t mask = table_.size() - 1;
  for (size_t h = HashSlot(key, table_shift_);; h = (h + 1) & mask) {
    const Slot& slot = table_[h];
    if (slot.cell < 0 || slot.key == key) return slot.cell;
  }
}

Status CheckVoxelKeyRange(const PointCloud& cloud, double cell, const char* what) {
  for (const Vector3f& p : cloud.xyz_m) {
    if (!p.allFinite()) return InvalidArgument(std::string(what) + ": a point is not finite");
    if ((p.cast<double>().cwiseAbs().array() / cell >= double(kVoxelKeyHalf - 2)).any())
      return OutOfRange(std::string(what) + ": a point lies outside the voxel key range");
  }
  return Status::Ok();
}

namespace {

// The candidates gathered around a cell, as separate coordinate arrays.
struct Candidates {
  std::vector<float> x, y, z;
  std::vector<uint32_t> index;
  size_t centre = 0;  // where the points of the middle cell begin

  void Clear() { x.clear(), y.clear(), z.clear(), index.clear(); }
  // The points of the 27 cells around cell (cx, cy, cz) of `grid`. Cells are
  // sorted by z, y, x: a row's cells along x follow each other, so the next
  // cell of a row is checked in place before it is looked up.
  void Gather(const CellIndex& grid, int64_t cx, int64_t cy, int64_t cz) {
    Clear();
    for (int64_t dz = -1; dz <= 1; ++dz)
      for (int64_t dy = -1; dy <= 1; ++dy) {
        int64_t c = -1;
        for (int64_t dx = -1; dx <= 1; ++dx) {
          if (dx == 0 && dy == 0 && dz == 0) centre = x.size();
          const uint64_t key = PackVoxelKey(cx + dx, cy + dy, cz + dz);
          if (c >= 0 && size_t(c + 1) < grid.cells() && grid.key(size_t(c + 1)) == key)
            ++c;
          else
            c = grid.Find(key);
          if (c < 0) continue;
          const uint32_t b = grid.begin(size_t(c)), e = grid.end(size_t(c));
          x.insert(x.end(), grid.x() + b, grid.x() + e);
          y.insert(y.end(), grid.y() + b, grid.y() + e);
          z.insert(z.end(), grid.z() + b, grid.z() + e);
          index.insert(index.end(), grid.index() + b, grid.index() + e);
        }
      }
  }
};

// Per-thread buffers of the selection below.
struct Scratch {
  std::vector<float> d2;
  std::vector<Neighbour> picked;
};

size_t CountWithin(const float* d2, size_t m, float r2) {
  size_t n = 0;
  for (size_t j = 0; j < m; ++j) n += d2[j] <= r2;
  return n;
}

// The k nearest of p among `c` within sqrt(r2), in no particular order, or
// all there are within it when fewer than k. p itself is candidate `self`.
std::span<const Neighbour> KNearestWithin(const Candidates& c, const Vector3f& p, size_t self,
                                          float r2, size_t k, Scratch& s) {
  const size_t m = c.x.size();
  if (s.d2.size() < m) s.d2.resize(m), s.picked.resize(m);
  float* d2 = s.d2.data();
  const float px = p.x(), py = p.y(), pz = p.z();
  const float *cx = c.x.data(), *cy = c.y.data(), *cz = c.z.data();
  const uint32_t* ci = c.index.data();
  for (size_t j = 0; j < m; ++j) {
    const float dx = cx[j] - px, dy = cy[j] - py, dz = cz[j] - pz;
    d2[j] = dx * dx + dy * dy + dz * dz;
  }
  d2[self] = std::numeric_limits<float>::infinity();
  // Shrink the radius while k still lie within it, until the exact selection
  // below has at most 2 k to sort out: counting is a vectorised pass, the
  // selection is not. On a surface the count grows with the squared radius.
  size_t n = CountWithin(d2, m, r2);
  float lo = 0;
  for (int step = 0; step < 8 && n > 2 * k; ++step) {
    float t = std::max(r2 * float(1.25 * double(k) / double(n)), lo + 0.25f * (r2 - lo));
    const size_t nt = CountWithin(d2, m, t);
    if (nt < k) {
      lo = t;
    } else {
      r2 = t, n = nt;
    }
  }
  Neighbour* out = s.picked.data();
  size_t w = 0;
  for (size_t j = 0; j < m; ++j) {
    out[w] = {d2[j], ci[j]};
    w += d2[j] <= r2;
  }
  if (w > k) {
    std::nth_element(out, out + (k - 1), out + w,
                     [](const Neighbour& a, const Neighbour& b) { return a.d2_m2 < b.d2_m2; });
    w = k;
  }
  return {out, w};
}

}  // namespace

Status VisitKNearest(const PointCloud& cloud, const KNearestOptions& o,
                     const Interrupter& interrupter,
                     const std::function<void(uint32_t, std::span<const Neighbour>)>& visit) {
  if (o.k < 1 || o.k > 256 || !(o.search_radius_m > 0))
    return InvalidArgument("neighbours: k in [1, 256] and search_radius_m > 0");
  HAZMAP_RETURN_IF_ERROR(CheckVoxelKeyRange(cloud, kMinCell, "neighbours"));
  if (cloud.size() == 0) return Status::Ok();
  // Cells of about k/3 points: the 27 gathered around a point on a surface
  // (which crosses ~9 of them) then hold a few times k candidates, whatever
  // the density. 5 cm suits a 2 cm accumulated scan; denser clouds get smaller
  // cells.
  double cell = std::max(kMinCell, std::min(0.05, o.search_radius_m));
  std::optional<CellIndex> fine(std::in_place, cloud.xyz_m, cell);
  const double per_cell = double(cloud.size()) / double(fine->cells());
  const double wanted = std::max(2.0, o.k / 3.0);
  if (per_cell > 1.5 * wanted && cell > kMinCell) {
    cell = std::max(kMinCell, cell * std::sqrt(wanted / per_cell));
    fine.emplace(cloud.xyz_m, cell);
  }
  const CellIndex& grid = *fine;
  // Points whose k-th neighbour may lie beyond the 27 cells search the 27 of a
  // grid whose cells are as large as the search radius: exact, and cheap
  // where points are sparse, which is where this happens.
  const CellIndex coarse(cloud.xyz_m, o.search_radius_m);
  const float r2_max = float(o.search_radius_m * o.search_radius_m);
  const size_t k = size_t(o.k);
  std::atomic<bool> cancelled{false};
  tbb::parallel_for(tbb::blocked_range<size_t>(0, grid.cells(), 256), [&](const auto& range) {
    if (cancelled || interrupter.cancelled()) {
      cancelled = true;
      return;
    }
    Candidates near, far;
    Scratch scratch;
    for (size_t c = range.begin(); c != range.end(); ++c) {
      int64_t cx, cy, cz;
      UnpackVoxelKey(grid.key(c), &cx, &cy, &cz);
      near.Gather(grid, cx, cy, cz);
      const Vector3f lo = Vector3f(float(cx), float(cy), float(cz)) * float(cell);
      for (uint32_t s = grid.begin(c); s != grid.end(c); ++s) {
        const Vector3f p(grid.x()[s], grid.y()[s], grid.z()[s]);
        const uint32_t i = grid.index()[s];
        // The gathered cube surely covers a ball of this radius around p.
        const float to_face =
            std::min((p - lo).minCoeff(), (lo + Vector3f::Constant(float(cell)) - p).minCoeff());
        const float reach =
            std::min(float(cell) + std::max(0.0f, to_face), float(o.search_radius_m));
        std::span<const Neighbour> found =
            KNearestWithin(near, p, near.centre + (s - grid.begin(c)), reach * reach, k, scratch);
        if (found.size() < k && reach * reach < r2_max) {  // sparse surroundings
          int64_t qx, qy, qz;
          UnpackVoxelKey(coarse.KeyOf(p), &qx, &qy, &qz);
          far.Gather(coarse, qx, qy, qz);
          const auto self = std::find(far.index.begin(), far.index.end(), i) - far.index.begin();
          found = KNearestWithin(far, p, size_t(self), r2_max, k, scratch);
        }
        visit(i, found);
      }
    }
  });
  if (cancelled) return Cancelled("neighbour search cancelled");
  return Status::Ok();
}

}  // namespace hazmap
