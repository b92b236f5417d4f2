// The visible volume against geometry whose answer is known: a sphere of
// returns, and the simulator's exact ray-cast visibility on a ship.
#include <gtest/gtest.h>

#include <cmath>

#include "processing/reconstruction/deskew.h"
#include "processing/visibility/visibility.h"
#include "sim/sensors.h"
#include "sim/ship.h"
#include "sim/walk.h"

namespace hazmap {
namespace {

using Eigen::Vector3f;

// Returns on a sphere of radius `r` in every direction of the field of view.
std::vector<Vector3f> SphereFrame(float r, const visibility::LidarFov& fov) {
  std::vector<Vector3f> pts;
  for (int i = 0; i < 20000; ++i) {
    const double z = -1.0 + 2.0 * (i + 0.5) / 20000, phi = i * 2.399963229728653;
    const Eigen::Vector3d d(std::sqrt(1 - z * z) * std::cos(phi),
                            std::sqrt(1 - z * z) * std::sin(phi), z);
    if (fov.Contains(d)) pts.push_back((r * d).cast<float>());
  }
  return pts;
}

TEST(VisibleVolumeTest, ASphereOfReturnsBoundsTheVolumeAtItsRangePlusTheMargin) {
  visibility::VisibleVolumeOptions o;
  const Result<visibility::VisibleVolume> v =
      visibility::VisibleVolume::Build(SphereFrame(5.f, o.fov), o);
  ASSERT_TRUE(v.ok()) << v.status().message();
  EXPECT_GT(v->triangle_count(), 10000u);
  size_t inside_near = 0, inside_margin = 0, inside_far = 0, n = 0;
  for (int i = 0; i < 3000; ++i) {
    const double az = 0.01 * i, el = (-5.0 + 55.0 * ((i * 37) % 1000) / 1000.0) * M_PI / 180;
    const Vector3f d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    inside_near += v->Contains(4.9f * d);
    inside_margin += v->Contains(5.04f * d);
    inside_far += v->Contains(5.06f * d);
    ++n;
  }
  // The chord planes of 1-degree triangles lie at most ~0.2 mm inside the sphere.
  EXPECT_EQ(inside_near, n);
  EXPECT_EQ(inside_margin, n);
  EXPECT_EQ(inside_far, 0u);
  // Out of the field of view (straight up, straight down): never visible.
  EXPECT_FALSE(v->Contains(Vector3f(0.f, 0.f, 1.f)));
  EXPECT_FALSE(v->Contains(Vector3f(0.1f, 0.f, -1.f)));
  EXPECT_FALSE(v->Contains(Vector3f(0.05f, 0.f, 0.f))) << "closer than the minimum range";
}

// Range noise of sigma 2 cm on the frame: averaging each vertex with its
// neighbours on the same surface tightens the volume's boundary around the
// true one, so a smaller margin keeps the surface in and what is behind out.
TEST(VisibleVolumeTest, SmoothingTheFramesRangesTightensTheBoundary) {
  visibility::VisibleVolumeOptions o;
  std::vector<Vector3f> frame = SphereFrame(5.f, o.fov);
  uint64_t state = 7;
  auto gauss = [&] {  // Box-Muller on a 64-bit LCG: fixed and portable
    auto u = [&] {
      state = state * 6364136223846793005ULL + 1442695040888963407ULL;
      return ((state >> 11) + 0.5) / 9007199254740992.0;
    };
    return std::sqrt(-2 * std::log(u())) * std::cos(2 * M_PI * u());
  };
  for (auto& p : frame) p *= static_cast<float>(1.0 + 0.02 * gauss() / 5.0);
  o.expansion_m = 0.0;
  // Share of directions where the boundary lies between 4.98 and 5.02 m.
  auto tight = [&](double smoothing_step_m) {
    o.smoothing_step_m = smoothing_step_m;
    const Result<visibility::VisibleVolume> v = visibility::VisibleVolume::Build(frame, o);
    EXPECT_TRUE(v.ok());
    int n = 0, within = 0;
    for (int i = 0; i < 4000; ++i) {
      const double az = 0.0157 * i, el = (-5.0 + 55.0 * ((i * 37) % 1000) / 1000.0) * M_PI / 180;
      const Vector3f d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      within += v->Contains(4.98f * d) && !v->Contains(5.02f * d);
      ++n;
    }
    return static_cast<double>(within) / n;
  };
  const double raw = tight(0.0), smoothed = tight(0.05);
  EXPECT_GT(smoothed, 0.9);
  EXPECT_GT(smoothed, raw + 0.1) << "raw " << raw;  // measured: 0.84 -> 0.98
}

TEST(VisibleVolumeTest, PlacedAtAPoseItTestsWorldPoints) {
  visibility::VisibleVolumeOptions o;
  o.fov.horizontal_deg = 90;  // a forward-looking lidar: the hull's back faces are dropped
  const Result<visibility::VisibleVolume> v =
      visibility::VisibleVolume::Build(SphereFrame(3.f, o.fov), o);
  ASSERT_TRUE(v.ok()) << v.status().message();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Vector3d(10, 0, 0);
  T.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  // Sensor x looks along world y.
  const std::vector<Vector3f> world = {{10, 2, 0.2f}, {10, 4, 0.2f}, {12, 0, 0.2f}, {10, -2, 0.2f}};
  std::vector<uint8_t> visible(world.size());
  EXPECT_EQ(v->Classify(world.data(), world.size(), T, visible.data()), 1u);
  EXPECT_EQ(visible, (std::vector<uint8_t>{1, 0, 0, 0}));
}

TEST(VisibleVolumeTest, RefusesFramesThatSpanNoVolume) {
  EXPECT_FALSE(visibility::VisibleVolume::Build({{1, 0, 0}, {0, 1, 0}, {0, 0, 0.5f}}).ok());
  const Result<visibility::VisibleVolume> flat =
      visibility::VisibleVolume::Build({{1, 0, 0}, {0, 1, 0}, {-1, 0, 0}, {0, -1, 0}});
  EXPECT_FALSE(flat.ok());
  visibility::VisibleVolumeOptions bad;
  bad.face_bins = 2;
  EXPECT_FALSE(visibility::VisibleVolume::Build(SphereFrame(1.f, bad.fov), bad).ok());
}

// The triangulation projects the directions from a gap between them. A 70
// degree field of view leaves most of the sphere for it, and the volume covers
// the field of view and nothing beside it; returns from all around leave none,
// and say so.
TEST(VisibleVolumeTest, ANarrowFieldOfViewIsCoveredAndReturnsAllAroundAreRefused) {
  visibility::VisibleVolumeOptions narrow;
  narrow.fov.horizontal_deg = 70;
  const Result<visibility::VisibleVolume> v =
      visibility::VisibleVolume::Build(SphereFrame(5.f, narrow.fov), narrow);
  ASSERT_TRUE(v.ok()) << v.status().message();
  for (int i = 0; i < 1000; ++i) {
    const double az = (-32.0 + 64.0 * (i % 100) / 100.0) * M_PI / 180,
                 el = (-5.0 + 55.0 * (i / 100) / 10.0) * M_PI / 180;
    const Vector3f d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    EXPECT_TRUE(v->Contains(4.9f * d)) << "az " << az << " el " << el;
    const Vector3f beside(std::cos(el) * std::cos(az + 1.2), std::cos(el) * std::sin(az + 1.2),
                          std::sin(el));
    EXPECT_FALSE(v->Contains(4.9f * beside));
  }
  visibility::VisibleVolumeOptions all;
  all.fov.elevation_min_deg = -90, all.fov.elevation_max_deg = 90;
  const Result<visibility::VisibleVolume> around =
      visibility::VisibleVolume::Build(SphereFrame(5.f, all.fov), all);
  ASSERT_FALSE(around.ok());
  EXPECT_EQ(around.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(around.status().message().find("surround the sensor"), std::string::npos)
      << around.status().message();
}

// On a simulated ship, against exact ray-cast visibility: the volume of one
// noisy, deskewed frame keeps the map points the pose saw and drops the hidden ones.
TEST(VisibleVolumeTest, MatchesExactVisibilityOnASimulatedShip) {
  const sim::ShipLayout layout = sim::GenerateShip({}, 4);
  sim::WalkOptions wo;
  wo.duration_s = 40;
  const sim::Walk walk = sim::Walk::Plan(layout.tour, wo, 4);
  const sim::LidarModel m;
  std::vector<StampedPose> poses;
  for (int k = 0; k < 400; ++k)
    poses.push_back({walk.start_s() + 0.1 * k, walk.PoseAt(walk.start_s() + 0.1 * k)});
  const TrajectoryInterpolator traj(poses);
  // The map: what every eighth frame saw, noise-free, in the world frame.
  std::vector<Vector3f> map;
  for (int k = 0; k < 400; k += 8) {
    const sim::LidarFrame f = sim::ScanFrame(layout.scene, walk, m, k, poses[k].stamp_s, 4);
    map.insert(map.end(), f.surface_world_m.begin(), f.surface_world_m.end());
  }
  visibility::VisibleVolumeOptions o;
  o.fov = {m.elevation_min_deg, m.elevation_max_deg, 360.0, m.min_range_m, m.max_range_m};
  std::vector<double> precision, recall;
  for (int k = 30; k < 400; k += 60) {
    PointCloud frame = sim::ScanFrame(layout.scene, walk, m, k, poses[k].stamp_s, 99).cloud;
    reconstruction::DeskewFrame(frame, poses[k].stamp_s, traj);
    const Result<visibility::VisibleVolume> v = visibility::VisibleVolume::Build(frame.xyz_m, o);
    ASSERT_TRUE(v.ok()) << v.status().message();
    std::vector<uint8_t> ours(map.size());
    v->Classify(map.data(), map.size(), poses[k].T_world_lidar, ours.data());
    size_t tp = 0, fp = 0, fn = 0;
    for (size_t i = 0; i < map.size(); ++i) {
      const bool truth =
          sim::IsVisible(layout.scene, m, poses[k].T_world_lidar, map[i].cast<double>());
      tp += ours[i] && truth;
      fp += ours[i] && !truth;
      fn += !ours[i] && truth;
    }
    ASSERT_GT(tp, 1000u);
    precision.push_back(static_cast<double>(tp) / (tp + fp));
    recall.push_back(static_cast<double>(tp) / (tp + fn));
  }
  std::sort(precision.begin(), precision.end());
  std::sort(recall.begin(), recall.end());
  const double p50 = precision[precision.size() / 2], r50 = recall[recall.size() / 2];
  EXPECT_GE(p50, 0.95) << "median precision";
  EXPECT_GE(r50, 0.90) << "median recall";
  std::printf("visibility on %zu poses: median precision %.3f recall %.3f\n", precision.size(), p50,
              r50);
}

}  // namespace
}  // namespace hazmap
