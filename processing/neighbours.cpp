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
  HugePageVector<std::pair<uint64_t, uint32_t>> order(n);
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

// The candidates around a cell: runs of the grid's slots, read in place.
struct Candidates {
  struct Run {
    uint32_t first, last;
  };
  Run runs[9];
  int count = 0;
  size_t size = 0;

  // The points of the 27 cells around cell (cx, cy, cz) of `grid`.
  void Gather(const CellIndex& grid, int64_t cx, int64_t cy, int64_t cz) {
    count = 0, size = 0;
    grid.ForEachRunAround(cx, cy, cz, [&](uint32_t first, uint32_t last) {
      runs[count++] = {first, last};
      size += last - first;
    });
  }
};

// Per-thread buffers of the selection below.
struct Scratch {
  std::vector<float> d2;
  std::vector<Neighbour> picked;
};

inline size_t CountWithin(const float* d2, size_t m, float r2) {
  uint32_t n = 0;  // 32-bit lanes: twice as many per vector as size_t
  for (size_t j = 0; j < m; ++j) n += d2[j] <= r2;
  return n;
}

// The k nearest of p among the candidates `c` of `grid` within sqrt(r2), in
// no particular order, or all there are within it when fewer than k. p itself
// is the grid's slot `self`, among them.
// The distance and counting passes vectorise: a clone for AVX2 (8 lanes) is
// picked at load time where the CPU has it.
__attribute__((target_clones("arch=x86-64-v3", "default"))) std::span<const Neighbour>
KNearestWithin(const CellIndex& grid, const Candidates& c, const Vector3f& p, uint32_t self,
               float r2, float guess_r2, size_t k, Scratch& s) {
  const size_t m = c.size;
  if (s.d2.size() < m) s.d2.resize(m), s.picked.resize(m);
  float* d2 = s.d2.data();
  const float px = p.x(), py = p.y(), pz = p.z();
  const float *gx = grid.x(), *gy = grid.y(), *gz = grid.z();
  size_t at = 0;
  for (int r = 0; r < c.count; ++r) {
    const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
    const float *x = gx + first, *y = gy + first, *z = gz + first;
    float* out = d2 + at;
    for (uint32_t j = 0; j < len; ++j) {
      const float dx = x[j] - px, dy = y[j] - py, dz = z[j] - pz;
      out[j] = dx * dx + dy * dy + dz * dz;
    }
    if (self - first < len) out[self - first] = std::numeric_limits<float>::infinity();
    at += len;
  }
  // Shrink the radius while k still lie within it, until at most 1.5 k are
  // left to choose from: counting is a vectorised pass, choosing is not. On a
  // surface the count grows with the squared radius. The caller's guess (the
  // previous point's k-th distance) usually gets there in one pass.
  size_t n = CountWithin(d2, m, r2);
  float lo = 0;
  const size_t enough = k + k / 2;
  if (guess_r2 > 0 && guess_r2 < r2 && n > enough) {
    const size_t ng = CountWithin(d2, m, guess_r2);
    if (ng < k)
      lo = guess_r2;
    else
      r2 = guess_r2, n = ng;
  }
  for (int step = 0; step < 8 && n > enough; ++step) {
    float t = std::max(r2 * float(1.25 * double(k) / double(n)), lo + 0.25f * (r2 - lo));
    const size_t nt = CountWithin(d2, m, t);
    if (nt < k) {
      lo = t;
    } else {
      r2 = t, n = nt;
    }
  }
  // Gather those within, without branches.
  Neighbour* out = s.picked.data();
  const uint32_t* gi = grid.index();
  size_t w = 0;
  at = 0;
  for (int r = 0; r < c.count; ++r) {
    const uint32_t first = c.runs[r].first, len = c.runs[r].last - first;
    const float* dr = d2 + at;
    const uint32_t* ir = gi + first;
    for (uint32_t j = 0; j < len; ++j) {
      out[w] = {dr[j], ir[j]};
      w += dr[j] <= r2;
    }
    at += len;
  }
  // Drop the farthest until k remain: usually a few, cheaper than a
  // selection's unpredictable branches.
  while (w > k) {
    size_t far = 0;
    for (size_t j = 1; j < w; ++j) far = out[j].d2_m2 > out[far].d2_m2 ? j : far;
    out[far] = out[--w];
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
      float guess = 0;
      for (uint32_t s = grid.begin(c); s != grid.end(c); ++s) {
        const Vector3f p(grid.x()[s], grid.y()[s], grid.z()[s]);
        const uint32_t i = grid.index()[s];
        // The gathered cube surely covers a ball of this radius around p.
        const float to_face =
            std::min((p - lo).minCoeff(), (lo + Vector3f::Constant(float(cell)) - p).minCoeff());
        const float reach =
            std::min(float(cell) + std::max(0.0f, to_face), float(o.search_radius_m));
        std::span<const Neighbour> found =
            KNearestWithin(grid, near, p, s, reach * reach, guess, k, scratch);
        if (found.size() < k && reach * reach < r2_max) {  // sparse surroundings
          int64_t qx, qy, qz;
          UnpackVoxelKey(coarse.KeyOf(p), &qx, &qy, &qz);
          far.Gather(coarse, qx, qy, qz);
          uint32_t self = 0;
          for (int r = 0; r < far.count; ++r)
            for (uint32_t j = far.runs[r].first; j < far.runs[r].last; ++j)
              if (coarse.index()[j] == i) self = j;
          found = KNearestWithin(coarse, far, p, self, r2_max, 0, k, scratch);
        }
        if (found.size() == k) {  // the next point's k-th neighbour lies about as far
          float kth = 0;
          for (const Neighbour& f : found) kth = std::max(kth, f.d2_m2);
          guess = 1.2f * kth;
        }
        visit(i, found);
      }
    }
  });
  if (cancelled) return Cancelled("neighbour search cancelled");
  return Status::Ok();
}

}  // namespace hazmap
