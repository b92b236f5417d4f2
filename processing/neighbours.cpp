#include "processing/neighbours.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <optional>
#include <string>

#include "processing/voxel_key.h"

namespace hazmap {
namespace {

using Eigen::Vector3f;

constexpr double kMinCell = 0.01;  // m: the finest search cell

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

Status CheckVoxelKeyRange(const PointCloud& cloud, double cell, const char* what) {
  for (const Vector3f& p : cloud.xyz_m) {
    if (!p.allFinite()) return InvalidArgument(std::string(what) + ": a point is not finite");
    if ((p.cast<double>().cwiseAbs().array() / cell >= double(kVoxelKeyHalf - 2)).any())
      return OutOfRange(std::string(what) + ": a point lies outside the voxel key range");
  }
  return Status::Ok();
}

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
  double cell = 0.05;
  std::optional<PointBuckets> buckets(std::in_place, cloud, cell);
  const double per_cell = double(cloud.size()) / double(buckets->cells.size());
  const double wanted = std::max(2.0, o.k / 3.0);
  if (per_cell > 1.5 * wanted) {
    cell = std::max(kMinCell, cell * std::sqrt(wanted / per_cell));
    buckets.emplace(cloud, cell);
  }
  const PointBuckets& grid = *buckets;
  const PointBuckets coarse(cloud, o.search_radius_m);
  const float r2_max = float(o.search_radius_m * o.search_radius_m);
  const size_t k = size_t(o.k);
  std::atomic<bool> cancelled{false};
  // Cell by cell: the 27 neighbouring cells are gathered once for all points of
  // a cell; a point whose k-th neighbour may lie beyond them searches the
  // coarse grid, whose cells are as large as the search radius.
  tbb::parallel_for(tbb::blocked_range<size_t>(0, grid.keys.size(), 256), [&](const auto& range) {
    if (cancelled || interrupter.cancelled()) {
      cancelled = true;
      return;
    }
    std::vector<uint32_t> near;
    std::vector<Neighbour> found;
    // `found` is a max-heap of the k nearest so far: its front is the k-th.
    auto farther = [](const Neighbour& a, const Neighbour& b) { return a.d2_m2 < b.d2_m2; };
    auto offer = [&](float v, uint32_t j) {
      if (found.size() < k) {
        found.push_back({v, j});
        std::push_heap(found.begin(), found.end(), farther);
      } else if (v < found.front().d2_m2) {
        std::pop_heap(found.begin(), found.end(), farther);
        found.back() = {v, j};
        std::push_heap(found.begin(), found.end(), farther);
      }
    };
    for (size_t r = range.begin(); r != range.end(); ++r) {
      int64_t cx, cy, cz;
      UnpackVoxelKey(grid.keys[r], &cx, &cy, &cz);
      near.clear();
      for (int64_t dz = -1; dz <= 1; ++dz)
        for (int64_t dy = -1; dy <= 1; ++dy)
          for (int64_t dx = -1; dx <= 1; ++dx)
            if (const auto* pts = grid.Find(cx + dx, cy + dy, cz + dz))
              near.insert(near.end(), pts->begin(), pts->end());
      const Vector3f lo = Vector3f(float(cx), float(cy), float(cz)) * float(cell);
      for (uint32_t i : grid.cells.at(grid.keys[r])) {
        const Vector3f& p = cloud.xyz_m[i];
        found.clear();
        for (uint32_t j : near)
          if (j != i) {
            const float v = (cloud.xyz_m[j] - p).squaredNorm();
            if (v <= r2_max) offer(v, j);
          }
        // The gathered cube surely covers a ball of this radius around p.
        const float to_face =
            std::min((p - lo).minCoeff(), (lo + Vector3f::Constant(float(cell)) - p).minCoeff());
        const float reach = float(cell) + std::max(0.0f, to_face);
        if (found.size() == k && found.front().d2_m2 <= reach * reach) {
          visit(i, std::span<const Neighbour>(found.data(), k));
          continue;
        }
        // Sparse surroundings: the 27 cells of the search radius's own grid
        // around p hold every point within the radius.
        found.clear();
        int64_t qx, qy, qz;
        UnpackVoxelKey(coarse.Key(p), &qx, &qy, &qz);
        for (int64_t dz = -1; dz <= 1; ++dz)
          for (int64_t dy = -1; dy <= 1; ++dy)
            for (int64_t dx = -1; dx <= 1; ++dx)
              if (const auto* pts = coarse.Find(qx + dx, qy + dy, qz + dz))
                for (uint32_t j : *pts) {
                  const float v = (cloud.xyz_m[j] - p).squaredNorm();
                  if (j != i && v <= r2_max) offer(v, j);
                }
        visit(i, std::span<const Neighbour>(found.data(), found.size()));
      }
    }
  });
  if (cancelled) return Cancelled("neighbour search cancelled");
  return Status::Ok();
}

}  // namespace hazmap
