// The label query product: voxels, instances and the per-node index, checked
// against brute force over the voxels, and the grid file round trip.
#include <gtest/gtest.h>

#include <map>
#include <random>

#include "processing/fusion/label_index.h"
#include "processing/fusion/label_map.h"
#include "storage/label_grid.h"
#include "tests/support/test_support.h"

namespace hazmap {
namespace {

// Points on a regular 2 cm lattice inside [lo, hi], all of one label.
void AddBlock(PointCloud& c, const Eigen::Vector3f& lo, const Eigen::Vector3f& hi, uint16_t label,
              float confidence) {
  for (float z = lo.z(); z <= hi.z(); z += 0.02f)
    for (float y = lo.y(); y <= hi.y(); y += 0.02f)
      for (float x = lo.x(); x <= hi.x(); x += 0.02f) {
        c.xyz_m.emplace_back(x, y, z);
        c.label.push_back(label);
        c.label_confidence.push_back(confidence);
        c.rgb.push_back({uint8_t(label * 20), 100, 50});
      }
}

fusion::LabelMap Build(const PointCloud& c, uint32_t min_instance_voxels = 8) {
  Result<fusion::PointVoxels> v = fusion::VoxelizePoints(c, 0.05);
  EXPECT_TRUE(v.ok());
  fusion::LabelMapOptions o;
  o.min_instance_voxels = min_instance_voxels;
  Result<fusion::LabelMap> m = fusion::BuildLabelMap(c, *v, {}, o, {});
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  return std::move(m).value();
}

TEST(LabelMap, SeparateBlobsOfAClassAreSeparateInstancesAndSpecksAreNone) {
  PointCloud c;
  AddBlock(c, {0.01f, 0.01f, 0.01f}, {0.49f, 0.19f, 0.19f}, 5, 0.9f);  // pipe A
  AddBlock(c, {1.01f, 0.01f, 0.01f}, {1.49f, 0.19f, 0.19f}, 5, 0.7f);  // pipe B, 0.5 m away
  AddBlock(c, {0.01f, 0.51f, 0.01f}, {1.49f, 0.53f, 0.99f}, 1, 0.8f);  // bulkhead
  AddBlock(c, {3.01f, 3.01f, 3.01f}, {3.03f, 3.03f, 3.03f}, 7, 0.5f);  // a 1-voxel speck
  const fusion::LabelMap m = Build(c);
  std::map<uint16_t, int> per_class;
  for (const fusion::LabelInstance& i : m.instances) ++per_class[i.label];
  EXPECT_EQ(per_class[5], 2);
  EXPECT_EQ(per_class[1], 1);
  EXPECT_EQ(per_class.count(7), 0u) << "a speck below min_instance_voxels is no instance";
  uint64_t points = 0;
  for (const fusion::LabelInstance& i : m.instances) {
    points += i.points;
    if (i.label == 5 && i.centroid_m.x() > 1.0) {
      EXPECT_NEAR(i.bounds_m.min_m.x(), 1.0, 1e-9);
      EXPECT_NEAR(i.bounds_m.max_m.x(), 1.5, 1e-9);
      EXPECT_NEAR(i.mean_confidence, 0.7, 1e-5);
      EXPECT_NEAR(i.centroid_m.y(), 0.1, 0.02);
    }
  }
  EXPECT_EQ(points + 8, c.size()) << "every labelled point but the speck's is in an instance";
  for (const fusion::LabelVoxel& v : m.voxels) EXPECT_EQ(v.rgb[1], 100);
}

TEST(LabelMap, TheDominantClassOfAVoxelWinsAndTouchingVoxelsJoin) {
  PointCloud c;
  // One voxel: 3 points of class 2, 1 of class 3.
  for (int k = 0; k < 4; ++k) {
    c.xyz_m.emplace_back(0.01f + 0.01f * float(k), 0.01f, 0.01f);
    c.label.push_back(k < 3 ? 2 : 3);
    c.label_confidence.push_back(1.f);
  }
  // Diagonal neighbours of class 2 (26-connectivity).
  c.xyz_m.emplace_back(0.06f, 0.06f, 0.06f);
  c.label.push_back(2);
  c.label_confidence.push_back(1.f);
  const fusion::LabelMap m = Build(c, 1);
  ASSERT_EQ(m.voxels.size(), 2u);
  EXPECT_EQ(m.voxels[0].label, 2);
  EXPECT_EQ(m.voxels[0].label_points, 3u);
  EXPECT_EQ(m.voxels[0].points, 4u);
  ASSERT_EQ(m.instances.size(), 1u);
  EXPECT_EQ(m.instances[0].voxels, 2u);
}

// Random clusters of random classes over a 20 m box.
PointCloud RandomScene(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> pos(-10, 10), size(0.1f, 2.0f), conf(0.2f, 1.0f);
  std::uniform_int_distribution<int> cls(1, 6);
  PointCloud c;
  for (int k = 0; k < 120; ++k) {
    const Eigen::Vector3f lo(pos(rng), pos(rng), pos(rng));
    const Eigen::Vector3f hi = lo + Eigen::Vector3f(size(rng), size(rng), 0.1f);
    const uint16_t l = uint16_t(cls(rng));
    const float f = conf(rng);
    for (float y = lo.y(); y <= hi.y(); y += 0.03f)
      for (float x = lo.x(); x <= hi.x(); x += 0.03f) {
        c.xyz_m.emplace_back(x, y, lo.z() + 0.05f * float(rng() % 3));
        c.label.push_back(rng() % 10 == 0 ? 0 : l);
        c.label_confidence.push_back(f);
      }
  }
  return c;
}

TEST(LabelIndex, CountsMatchBruteForceOverTheVoxelsInAxisAndOrientedBoxes) {
  const PointCloud c = RandomScene(7);
  auto map = std::make_shared<const fusion::LabelMap>(Build(c));
  const fusion::LabelIndex index(map);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> pos(-11, 11), ext(0.2, 8), angle(-3.14, 3.14);
  uint64_t aggregated = 0;
  for (int q = 0; q < 200; ++q) {
    const Eigen::Vector3d centre(pos(rng), pos(rng), pos(rng));
    const Eigen::Vector3d half(ext(rng), ext(rng), ext(rng));
    Result<Region> region =
        q % 2 == 0
            ? Region::FromAxisAligned({centre - half, centre + half})
            : Region::FromOriented({centre, half,
                                    Eigen::Quaterniond(Eigen::AngleAxisd(
                                        angle(rng), Eigen::Vector3d(0.3, 0.2, 1.0).normalized()))});
    ASSERT_TRUE(region.ok());
    fusion::LabelQueryOptions o;
    // Counts only (the servers' usual question) on half the boxes.
    o.max_voxels = q % 4 < 2 ? 1'000'000 : 0;
    if (q % 5 == 0) o.classes = {2, 4};
    const fusion::LabelQueryResult r = index.Query(*region, o);
    aggregated += r.nodes_aggregated;
    // Brute force.
    std::map<uint16_t, std::pair<uint64_t, uint64_t>> classes;  // voxels, points
    std::map<std::pair<uint32_t, uint16_t>, uint64_t> instances;
    std::vector<uint32_t> voxels;
    for (uint32_t i = 0; i < map->voxels.size(); ++i) {
      const fusion::LabelVoxel& v = map->voxels[i];
      if (v.label == 0 || !region->Contains(map->Center(v))) continue;
      if (!o.classes.empty() && v.label != 2 && v.label != 4) continue;
      ++classes[v.label].first;
      classes[v.label].second += v.label_points;
      ++instances[{v.instance, v.label}];
      voxels.push_back(i);
    }
    ASSERT_EQ(r.classes.size(), classes.size()) << "query " << q;
    for (const fusion::LabelCount& k : r.classes) {
      EXPECT_EQ(k.voxels, classes[k.label].first) << "query " << q << " class " << k.label;
      EXPECT_EQ(k.points, classes[k.label].second) << "query " << q << " class " << k.label;
    }
    ASSERT_EQ(r.instances.size(), instances.size()) << "query " << q;
    for (const fusion::LabelCount& k : r.instances)
      EXPECT_EQ(k.voxels, (instances[{k.instance, k.label}])) << "query " << q;
    if (o.max_voxels > 0)
      EXPECT_EQ(r.voxels, voxels) << "query " << q;
    else
      EXPECT_TRUE(r.voxels.empty()) << "query " << q;
    EXPECT_FALSE(r.voxels_truncated);
  }
  EXPECT_GT(aggregated, 100u) << "whole nodes are added without visiting their voxels";
}

TEST(LabelIndex, VoxelListsStopAtTheLimitAndSayThey) {
  const PointCloud c = RandomScene(3);
  auto map = std::make_shared<const fusion::LabelMap>(Build(c));
  const fusion::LabelIndex index(map);
  fusion::LabelQueryOptions o;
  o.max_voxels = 10;
  const fusion::LabelQueryResult r = index.Query(
      *Region::FromAxisAligned({Eigen::Vector3d::Constant(-20), Eigen::Vector3d::Constant(20)}), o);
  EXPECT_EQ(r.voxels.size(), 10u);
  EXPECT_TRUE(r.voxels_truncated);
  uint64_t labelled = 0;
  for (const fusion::LabelVoxel& v : map->voxels) labelled += v.label != 0;
  uint64_t counted = 0;
  for (const fusion::LabelCount& k : r.classes) counted += k.voxels;
  EXPECT_EQ(counted, labelled) << "a box around everything counts every labelled voxel";
}

TEST(VoxelViews, KeepTheImagesThatSawAVoxelBestNearTheBestDistance) {
  PointCloud c;
  for (int k = 0; k < 5; ++k) c.xyz_m.emplace_back(0.01f * float(k), 0.01f, 0.01f);
  Result<fusion::PointVoxels> v = fusion::VoxelizePoints(c, 0.05);
  ASSERT_TRUE(v.ok());
  fusion::VoxelViews views(c, *v, 2);
  CameraModel cam;
  cam.width = 640, cam.height = 400, cam.fx = cam.fy = 300, cam.cx = 320, cam.cy = 200;
  // Cameras on the x axis looking back at the origin (z forward = -x).
  auto at = [](double x) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() << 0, 0, -1, 1, 0, 0, 0, -1, 0;  // columns: x_cam = y, y_cam = -z, z_cam = -x
    T.translation() = Eigen::Vector3d(x, 0, 0);
    return T;
  };
  Eigen::Isometry3d away = at(2.5);  // turned about its y axis: the voxel is behind it
  away.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  views.Add(0, cam, at(10), {0, 1, 2, 3, 4});   // far: w_dist small
  views.Add(1, cam, at(2.5), {0, 1});           // best distance, 2 points
  views.Add(2, cam, at(2.5), {0, 1, 2, 3, 4});  // best distance, 5 points
  views.Add(3, cam, away, {0, 1, 2, 3, 4});     // the lidar saw it, the camera did not
  const std::vector<int32_t> best = views.Release();
  ASSERT_EQ(best.size(), 2u);
  EXPECT_EQ(best[0], 2);
  EXPECT_EQ(best[1], 1);
}

TEST(LabelGrid, WritesAndReadsBackEveryVoxelViewAndInstance) {
  const PointCloud c = RandomScene(5);
  Result<fusion::PointVoxels> v = fusion::VoxelizePoints(c, 0.05);
  ASSERT_TRUE(v.ok());
  fusion::VoxelViews views(c, *v, 3);
  std::vector<uint32_t> all(c.size());
  for (uint32_t i = 0; i < all.size(); ++i) all[i] = i;
  CameraModel cam;
  cam.width = 640, cam.height = 400, cam.fx = cam.fy = 100, cam.cx = 320, cam.cy = 200;
  Eigen::Isometry3d above = Eigen::Isometry3d::Identity();  // looking down from 30 m
  above.linear() << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  above.translation() = Eigen::Vector3d(0, 0, 30);
  views.Add(4, cam, above, all);
  views.Add(9, cam, above, {0, 1, 2});
  fusion::LabelMapOptions o;
  o.views_per_voxel = 3;
  Result<fusion::LabelMap> m = fusion::BuildLabelMap(c, *v, views.Release(), o, {});
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  test::TempDir dir;
  ASSERT_TRUE(storage::WriteLabelGrids(dir.path() / "labels.vdb", *m).ok());
  Result<fusion::LabelMap> back = storage::ReadLabelGrids(dir.path() / "labels.vdb");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_DOUBLE_EQ(back->voxel_m, 0.05);
  ASSERT_EQ(back->voxels.size(), m->voxels.size());
  for (size_t i = 0; i < m->voxels.size(); ++i) {
    const fusion::LabelVoxel &a = m->voxels[i], &b = back->voxels[i];
    ASSERT_EQ(a.key, b.key);
    EXPECT_EQ(a.label, b.label);
    EXPECT_EQ(a.points, b.points);
    EXPECT_EQ(a.label_points, b.label_points);
    EXPECT_EQ(a.instance, b.instance);
    EXPECT_FLOAT_EQ(a.confidence, b.confidence);
  }
  EXPECT_EQ(back->views, m->views);
  ASSERT_EQ(back->instances.size(), m->instances.size());
  for (size_t i = 0; i < m->instances.size(); ++i) {
    EXPECT_EQ(back->instances[i].points, m->instances[i].points);
    EXPECT_TRUE(back->instances[i].centroid_m.isApprox(m->instances[i].centroid_m, 1e-9));
  }
  EXPECT_EQ(storage::ReadLabelGrids(dir.path() / "missing.vdb").status().code(),
            StatusCode::kDataLoss);
}

}  // namespace
}  // namespace hazmap
