#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <mutex>
#include <random>
#include <string>
#include <tuple>

#include "processing/core/huge_pages.h"
#include "processing/core/region.h"
#include "processing/core/simd_clones.h"
#include "processing/core/voxel_key.h"
#include "processing/core/voxel_map.h"
#include "processing/reconstruction/accumulate.h"
#include "processing/spatial/k_nearest.h"

namespace hazmap {
namespace {

// A scratch array freed is the memory of the next one of its size: no page
// faults the second time. Other sizes get their own; what is kept is bounded.
TEST(HugePageBlocks, AFreedArrayIsReusedBySameSizedOnesAndTheKeptBytesAreBounded) {
  const float* first;
  {
    HugePageVector<float> a(3 << 20);  // 12 MB
    first = a.data();
  }
  EXPECT_GE(KeptHugeBlockBytes(), size_t{12} << 20);
  {
    HugePageVector<float> b(3 << 20);
    EXPECT_EQ(b.data(), first);
    HugePageVector<float> c(5 << 20);  // 20 MB: not the 12 MB block
    EXPECT_NE(c.data(), first);
  }
  const size_t block = size_t{64} << 20;
  std::vector<void*> blocks;
  for (size_t i = 0; i < kKeptHugeBlockBytes / block + 2; ++i)
    blocks.push_back(AcquireHugeBlock(block));  // untouched: no memory used
  for (void* b : blocks) ReleaseHugeBlock(b, block);
  EXPECT_LE(KeptHugeBlockBytes(), kKeptHugeBlockBytes);
  EXPECT_GE(KeptHugeBlockBytes(), kKeptHugeBlockBytes - block);
  FreeKeptHugeBlocks();
  EXPECT_EQ(KeptHugeBlockBytes(), 0u);
}

TEST(Region, RejectsMinAboveMaxAndNaN) {
  auto bad = Region::FromAxisAligned({{1, 0, 0}, {0, 1, 1}});
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("axis x"), std::string::npos);
  auto nan = Region::FromAxisAligned({{0, 0, 0}, {1, std::nan(""), 1}});
  EXPECT_EQ(nan.status().code(), StatusCode::kInvalidArgument);
  auto zero_q = Region::FromOriented({{0, 0, 0}, {1, 1, 1}, Eigen::Quaterniond(0, 0, 0, 0)});
  EXPECT_EQ(zero_q.status().code(), StatusCode::kInvalidArgument);
}

TEST(Region, OrientedBoxMatchesBruteForceInItsFrame) {
  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
  auto r = Region::FromOriented({{1, 2, 3}, {0.5, 1.0, 2.0}, q});
  ASSERT_TRUE(r.ok());
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-3, 6);
  const AxisAlignedBox bounds = r->Bounds();
  for (int i = 0; i < 20000; ++i) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    const Eigen::Vector3d local = q.conjugate() * (p - Eigen::Vector3d(1, 2, 3));
    const bool inside =
        std::abs(local.x()) <= 0.5 && std::abs(local.y()) <= 1.0 && std::abs(local.z()) <= 2.0;
    ASSERT_EQ(r->Contains(p), inside);
    if (inside) {  // the bounds must enclose every inside point
      ASSERT_TRUE((p.array() >= bounds.min_m.array() - 1e-12).all());
      ASSERT_TRUE((p.array() <= bounds.max_m.array() + 1e-12).all());
    }
  }
}

TEST(VoxelAccumulator, CentroidsMatchBruteForce) {
  reconstruction::AccumulateOptions o;
  o.voxel_size_m = 0.1;
  o.min_range_m = 0.0;
  reconstruction::VoxelAccumulator acc(o);
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-2, 2);
  const Eigen::Isometry3d T =
      Eigen::Translation3d(10, -5, 1) * Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ());
  // Brute force: world point -> voxel key -> (sum, count).
  std::map<std::tuple<long, long, long>, std::pair<Eigen::Vector3d, int>> expected;
  for (int f = 0; f < 3; ++f) {
    PointCloud frame;
    for (int i = 0; i < 5000; ++i) {
      frame.xyz_m.emplace_back(u(rng), u(rng), u(rng));
      frame.intensity.push_back(float(i % 7));
      const Eigen::Vector3d w = T * frame.xyz_m.back().cast<double>();
      auto [it, fresh] =
          expected.try_emplace({long(std::floor(w.x() / 0.1)), long(std::floor(w.y() / 0.1)),
                                long(std::floor(w.z() / 0.1))},
                               Eigen::Vector3d::Zero(), 0);
      auto& e = it->second;
      e.first += w;
      e.second += 1;
    }
    frame.xyz_m.emplace_back(NAN, 0.f, 0.f);  // skipped, not an error
    frame.intensity.push_back(0.f);
    ASSERT_TRUE(acc.Add(frame, T).ok());
  }
  const PointCloud out = acc.Extract();
  ASSERT_EQ(out.size(), expected.size());
  ASSERT_EQ(out.intensity.size(), out.size());
  EXPECT_EQ(acc.points_added(), 15000u);
  for (const Eigen::Vector3f& p : out.xyz_m) {
    const Eigen::Vector3d d = p.cast<double>();
    const auto it = expected.find({long(std::floor(d.x() / 0.1)), long(std::floor(d.y() / 0.1)),
                                   long(std::floor(d.z() / 0.1))});
    ASSERT_NE(it, expected.end());
    const Eigen::Vector3d centroid = it->second.first / it->second.second;
    EXPECT_LT((centroid - d).norm(), 1e-4);
  }
}

TEST(VoxelAccumulator, RangeFilterAndValidation) {
  EXPECT_FALSE(reconstruction::AccumulateOptions{.voxel_size_m = 0}.Validate().ok());
  EXPECT_FALSE(
      (reconstruction::AccumulateOptions{.voxel_size_m = 0.1, .min_range_m = 5, .max_range_m = 1})
          .Validate()
          .ok());
  reconstruction::AccumulateOptions o;
  o.min_range_m = 1.0;
  o.max_range_m = 10.0;
  reconstruction::VoxelAccumulator acc(o);
  PointCloud f;
  f.xyz_m = {{0.5f, 0, 0}, {5, 0, 0}, {20, 0, 0}};
  ASSERT_TRUE(acc.Add(f, Eigen::Isometry3d::Identity()).ok());
  const PointCloud out = acc.Extract();
  ASSERT_EQ(out.size(), 1u);
  EXPECT_FLOAT_EQ(out.xyz_m[0].x(), 5.f);
  EXPECT_TRUE(out.intensity.empty());
}

TEST(VoxelAccumulator, PointOutsideKeyRangeIsAnError) {
  reconstruction::VoxelAccumulator acc(
      {.voxel_size_m = 0.001, .min_range_m = 0, .max_range_m = 1e9});
  PointCloud f;
  f.xyz_m = {{5000.f, 0, 0}};  // 5e6 voxels > 2^20
  const Status s = acc.Add(f, Eigen::Isometry3d::Identity());
  EXPECT_EQ(s.code(), StatusCode::kOutOfRange);
}

// Every point of `pts` sits once in `grid`, at its position, in the cell
// whose key is key_of(point), which grid.KeyOf gives too; cells are in key
// order and each is found by its key. Within a cell, in_order(i, j) holds
// for consecutive points i, j.
template <typename KeyOfPoint, typename InOrder>
void ExpectEachPointOnceInItsCell(const spatial::CellIndex& grid,
                                  const std::vector<Eigen::Vector3f>& pts, KeyOfPoint key_of,
                                  InOrder in_order) {
  std::vector<int> seen(pts.size(), 0);
  for (size_t c = 0; c < grid.cells(); ++c) {
    if (c > 0) {
      EXPECT_LT(grid.key(c - 1), grid.key(c));
    }
    EXPECT_EQ(grid.Find(grid.key(c)), int64_t(c));
    ASSERT_LT(grid.begin(c), grid.end(c));
    for (uint32_t s = grid.begin(c); s != grid.end(c); ++s) {
      const uint32_t i = grid.index()[s];
      ++seen[i];
      ASSERT_EQ(key_of(pts[i]), grid.key(c));
      EXPECT_EQ(grid.KeyOf(pts[i]), grid.key(c));
      EXPECT_EQ(Eigen::Vector3f(grid.x()[s], grid.y()[s], grid.z()[s]), pts[i]);
      if (s > grid.begin(c)) {
        EXPECT_TRUE(in_order(grid.index()[s - 1], i));
      }
    }
  }
  EXPECT_TRUE(std::all_of(seen.begin(), seen.end(), [](int n) { return n == 1; }));
}

// Every point sits in the cell of its key, once, a cell's points in index
// order; cells are in key order and each is found by its key, absent ones are
// not.
void ExpectIndexHoldsEveryPoint(const std::vector<Eigen::Vector3f>& pts, double cell) {
  const spatial::CellIndex grid(pts, cell);
  ExpectEachPointOnceInItsCell(
      grid, pts, [&](const Eigen::Vector3f& p) { return VoxelKeyOf(p, cell); },
      [](uint32_t i, uint32_t j) { return i < j; });
  EXPECT_EQ(grid.Find(PackVoxelKey(100000, 100000, 100000)), -1);
  // A sweep in ascending order finds the runs the hash table does, whether it
  // starts at the first cell or part way through, and whether it visits every
  // cell (mostly the next of a row) or skips some.
  using Runs = std::vector<std::pair<uint32_t, uint32_t>>;
  for (int reach : {1, 2})
    for (size_t first : {size_t{0}, grid.cells() / 3}) {
      spatial::CellIndex::Sweep sweep(grid, reach);
      for (size_t c = first; c < grid.cells(); c += first == 0 ? 1 : 1 + c % 3) {
        int64_t cx, cy, cz;
        UnpackVoxelKey(grid.key(c), &cx, &cy, &cz);
        Runs hashed, swept;
        grid.ForEachRunAround(
            cx, cy, cz, [&](uint32_t b, uint32_t e) { hashed.emplace_back(b, e); }, reach);
        sweep.ForEachRunAround(c, [&](uint32_t b, uint32_t e) { swept.emplace_back(b, e); });
        ASSERT_EQ(swept, hashed) << "cell " << c << ", reach " << reach;
      }
    }
}

std::vector<Eigen::Vector3f> RandomSlab(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.3f, 2.1f);
  std::vector<Eigen::Vector3f> pts(static_cast<size_t>(n));
  for (auto& p : pts) p = {u(rng), u(rng), 0.1f * u(rng)};
  pts.push_back(pts[7]);  // a duplicate
  return pts;
}

TEST(VoxelKey, CellsFromTheReciprocalEqualThoseFromTheDivision) {
  // Random coordinates, and coordinates on and next to cell borders, where
  // the product and the quotient may round to different sides.
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-2000.0, 2000.0);
  for (double cell : {0.01, 0.02, 0.05, 0.08, 0.1, 0.25, 0.5, 1.0 / 3.0}) {
    const double inv = 1 / cell;
    for (int i = 0; i < 200000; ++i) {
      double v = u(rng);
      if (i % 2) v = std::round(v / cell) * cell;  // a multiple of the cell, as rounded
      if (i % 4 == 3) v = std::nextafter(v, i % 8 == 3 ? 1e9 : -1e9);
      ASSERT_EQ(CellOf(v, cell, inv), FloorToInt64(v / cell)) << v << " / " << cell;
    }
  }
  EXPECT_EQ(VoxelKeyOf(Eigen::Vector3d(-0.0, 0.02, -0.02), 0.02), PackVoxelKey(0, 1, -1));
}

TEST(VoxelMap, MatchesStdMapThroughInsertsAndErasesOfClusteredKeys) {
  // Neighbouring voxels' keys, as the refiner's map holds them: long runs of
  // slots, through which erasing must close up without losing a key.
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> axis(-12, 12), op(0, 9);
  VoxelMap<std::pair<uint64_t, int>> map;
  std::map<uint64_t, int> truth;
  for (int step = 0; step < 200000; ++step) {
    const uint64_t key = PackVoxelKey(axis(rng), axis(rng), axis(rng) / 4);
    if (op(rng) < 4) {
      map.Erase(key);
      truth.erase(key);
    } else {
      auto& v = map[key];
      if (v.first == 0) v.first = key;  // a fresh value, default-constructed
      ASSERT_EQ(v.first, key);
      truth[key] = v.second = step;
    }
    if (step % 997 == 0) {
      ASSERT_EQ(map.size(), truth.size());
      for (int x = -12; x <= 12; ++x)
        for (int y = -12; y <= 12; ++y)
          for (int z = -3; z <= 3; ++z) {
            const uint64_t k = PackVoxelKey(x, y, z);
            const auto* found = map.Find(k);
            const auto it = truth.find(k);
            ASSERT_EQ(found != nullptr, it != truth.end()) << x << " " << y << " " << z;
            if (found) {
              ASSERT_EQ(found->second, it->second);
            }
          }
    }
  }
  EXPECT_GT(truth.size(), 1000u);  // the map held many keys at once
  for (const auto& [k, v] : truth) map.Erase(k);
  EXPECT_TRUE(map.empty());
  EXPECT_EQ(map.Find(PackVoxelKey(0, 0, 0)), nullptr);
}

TEST(VoxelMap, ValuesStayInInsertionOrderAndAnEraseMovesTheLastIntoTheHole) {
  VoxelMap<int> map;
  for (int i = 0; i < 100; ++i) map[PackVoxelKey(i % 10, i / 10, 0)] = i;
  for (int i = 0; i < 100; ++i) ASSERT_EQ(map.values()[size_t(i)], i);
  map.Erase(PackVoxelKey(0, 0, 0));
  ASSERT_EQ(map.size(), 99u);
  EXPECT_EQ(map.values()[0], 99);
  EXPECT_EQ(*map.Find(PackVoxelKey(9, 9, 0)), 99);
  EXPECT_EQ(map.Find(PackVoxelKey(0, 0, 0)), nullptr);
}

// With AVX-512, keys 16 points at a time where the arithmetic is exact, the
// others one by one: points on cell borders (of the 0.125 m cells) take the
// division.
TEST(CellIndex, HoldsEveryPointOnceInItsCellAndFindsCellsByKey) {
  std::vector<Eigen::Vector3f> pts = RandomSlab(5000, 5);
  for (int i = 0; i < 64; ++i)
    pts[53 * size_t(i)] = Eigen::Vector3f(0.125f * float(i % 8), -0.125f * float(i % 3), 0.25f);
  for (bool avx512 : {true, false}) {
    SCOPED_TRACE(avx512 ? "AVX-512 allowed" : "AVX-512 not allowed");
    Avx512Allowed() = avx512;
    ExpectIndexHoldsEveryPoint(pts, 0.15);
    ExpectIndexHoldsEveryPoint(pts, 0.125);
  }
  Avx512Allowed() = true;
  EXPECT_EQ(spatial::CellIndex({}, 0.15).cells(), 0u);
}

// Cells numbered densely within the cloud's box are sorted by a radix sort;
// a box of more than 2^32 cells takes the comparison sort instead.
TEST(CellIndex, CloudsSpreadOverKilometresAreIndexedToo) {
  std::vector<Eigen::Vector3f> pts = RandomSlab(3000, 6);
  for (float x : {-3000.f, 2999.f})
    for (float y : {-2500.f, 2000.f}) pts.emplace_back(x, y, 310.f), pts.emplace_back(x, y, -290.f);
  ExpectIndexHoldsEveryPoint(pts, 0.15);
}

// A coarsened index groups the fine cells: every point once, in the fine
// cell's cell divided by the factor (which KeyOf gives too), the fine cells
// in key order within a cell. At 5 cm x 5 it is the 25 cm index built from
// the points, cell for cell. The kilometre-wide cloud takes the comparison
// sort of cells.
void ExpectCoarsenedGroupsTheFineCells(const std::vector<Eigen::Vector3f>& pts) {
  const spatial::CellIndex fine(pts, 0.05);
  for (int factor : {1, 3, 5}) {
    SCOPED_TRACE("factor " + std::to_string(factor));
    ExpectEachPointOnceInItsCell(
        spatial::CellIndex(fine, factor), pts,
        [&](const Eigen::Vector3f& p) {
          int64_t x, y, z;
          UnpackVoxelKey(VoxelKeyOf(p, 0.05), &x, &y, &z);
          return PackVoxelKey(FloorDiv(x, factor), FloorDiv(y, factor), FloorDiv(z, factor));
        },
        [&](uint32_t i, uint32_t j) {  // fine cells in key order, points in index order
          const uint64_t a = VoxelKeyOf(pts[i], 0.05), b = VoxelKeyOf(pts[j], 0.05);
          return a < b || (a == b && i < j);
        });
  }
  const spatial::CellIndex coarse(fine, 5), direct(pts, 0.25);
  ASSERT_EQ(coarse.cells(), direct.cells());
  for (size_t c = 0; c < direct.cells(); ++c) {
    EXPECT_EQ(coarse.key(c), direct.key(c));
    EXPECT_EQ(coarse.end(c), direct.end(c));
  }
  // Each fine cell's points, in order, where FinerCellStart says.
  for (size_t c = 0; c < fine.cells(); ++c)
    for (uint32_t s = fine.begin(c); s != fine.end(c); ++s)
      ASSERT_EQ(coarse.index()[coarse.FinerCellStart(c) + (s - fine.begin(c))], fine.index()[s])
          << "fine cell " << c;
}

TEST(CellIndex, ACoarsenedIndexGroupsTheFineCells) {
  ExpectCoarsenedGroupsTheFineCells(RandomSlab(5000, 8));
  std::vector<Eigen::Vector3f> pts = RandomSlab(3000, 9);
  for (float x : {-3000.f, 2999.f})
    for (float y : {-2500.f, 2000.f}) pts.emplace_back(x, y, 310.f), pts.emplace_back(x, y, -290.f);
  ExpectCoarsenedGroupsTheFineCells(pts);
  EXPECT_EQ(spatial::CellIndex(spatial::CellIndex({}, 0.05), 5).cells(), 0u);
}

// The mean distance to the k nearest, against brute force: on a lattice of
// binary fractions, where many neighbours lie at exactly the same distance,
// and on random points with gaps that leave some with fewer than k in reach.
void ExpectBruteForceMeans(const PointCloud& cloud, const spatial::KNearestOptions& o) {
  std::vector<float> mean(cloud.size());
  ASSERT_TRUE(spatial::MeanKNearestDistances(cloud, o, {}, mean).ok());
  for (size_t i = 0; i < cloud.size(); ++i) {
    std::vector<double> d;
    for (size_t j = 0; j < cloud.size(); ++j) {
      const double v = (cloud.xyz_m[j] - cloud.xyz_m[i]).cast<double>().norm();
      if (j != i && v <= o.search_radius_m) d.push_back(v);
    }
    std::sort(d.begin(), d.end());
    double s = 0;
    for (int k = 0; k < o.k; ++k) s += k < int(d.size()) ? d[size_t(k)] : o.search_radius_m;
    ASSERT_NEAR(mean[i], s / o.k, 2e-6) << "point " << i;
  }
}

// Points on a lattice of binary fractions (many at exactly the same
// distances), with a regular pattern of holes.
PointCloud HoledLattice(int nx, int ny) {
  PointCloud lattice;
  for (int x = 0; x < nx; ++x)
    for (int y = 0; y < ny; ++y)
      if ((x * 7 + y * 3) % 11 != 0) lattice.xyz_m.emplace_back(x / 64.f, y / 64.f, (x % 3) / 64.f);
  return lattice;
}

TEST(MeanKNearestDistances, MatchesBruteForceWithTiesAndGaps) {
  const PointCloud lattice = HoledLattice(40, 30);
  ExpectBruteForceMeans(lattice, {16, 0.25});
  ExpectBruteForceMeans(lattice, {40, 0.1});
  PointCloud sparse;
  for (const Eigen::Vector3f& p : RandomSlab(1500, 8)) sparse.xyz_m.push_back(p * 0.6f);
  ExpectBruteForceMeans(sparse, {16, 0.25});
  std::vector<float> wrong(3);
  EXPECT_EQ(spatial::MeanKNearestDistances(sparse, {}, {}, wrong).code(),
            StatusCode::kInvalidArgument);
}

// The neighbours themselves, against brute force on the same clouds: each
// point visited once, at its own position, with its k nearest (their
// distances, ties in any order) and each neighbour's position.
void ExpectBruteForceNeighbours(const PointCloud& cloud, const spatial::KNearestOptions& o) {
  std::vector<std::vector<float>> found(cloud.size());
  std::vector<int> visits(cloud.size(), 0);
  std::mutex mutex;
  ASSERT_TRUE(spatial::VisitKNearest(cloud, o, {},
                                     [&](uint32_t i, const Eigen::Vector3f& p,
                                         std::span<const spatial::Neighbour> nearest) {
                                       std::lock_guard<std::mutex> lock(mutex);
                                       ++visits[i];
                                       EXPECT_EQ(p, cloud.xyz_m[i]);
                                       for (const spatial::Neighbour& q : nearest) {
                                         EXPECT_EQ(q.xyz_m, cloud.xyz_m[q.index]);
                                         EXPECT_NE(q.index, i);
                                         found[i].push_back(q.d2_m2);
                                       }
                                     })
                  .ok());
  for (size_t i = 0; i < cloud.size(); ++i) {
    ASSERT_EQ(visits[i], 1) << "point " << i;
    std::vector<float> d2;
    for (size_t j = 0; j < cloud.size(); ++j) {
      const float v = (cloud.xyz_m[j] - cloud.xyz_m[i]).squaredNorm();
      if (j != i && v <= float(o.search_radius_m * o.search_radius_m)) d2.push_back(v);
    }
    std::sort(d2.begin(), d2.end());
    d2.resize(std::min(d2.size(), size_t(o.k)));
    std::sort(found[i].begin(), found[i].end());
    ASSERT_EQ(found[i].size(), d2.size()) << "point " << i;
    for (size_t k = 0; k < d2.size(); ++k)
      ASSERT_NEAR(found[i][k], d2[k], 1e-6 * d2[k]) << "point " << i;  // float rounding
  }
}

TEST(VisitKNearest, MatchesBruteForceWithTiesAndGaps) {
  ExpectBruteForceNeighbours(HoledLattice(30, 20), {16, 0.25});
  PointCloud sparse;
  for (const Eigen::Vector3f& p : RandomSlab(1200, 9)) sparse.xyz_m.push_back(p * 0.6f);
  ExpectBruteForceNeighbours(sparse, {16, 0.25});
}

}  // namespace
}  // namespace hazmap
