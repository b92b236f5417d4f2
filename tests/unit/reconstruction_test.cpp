// Deskew, density-gradient denoising and outlier removal, checked against the
// simulator's truth, brute force and constructed clouds.
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <iostream>
#include <limits>
#include <string>

#include "processing/core/simd_clones.h"
#include "processing/core/voxel_key.h"
#include "processing/reconstruction/denoise.h"
#include "processing/reconstruction/deskew.h"
#include "processing/reconstruction/normals.h"
#include "processing/reconstruction/refine.h"
#include "processing/reconstruction/statistical_outliers.h"
#include "sim/rng.h"
#include "sim/sensors.h"
#include "sim/ship.h"
#include "sim/walk.h"

namespace hazmap {
namespace {

using Eigen::Vector3d;
using Eigen::Vector3f;

TEST(DeskewTest, InterpolatesAndExtrapolatesSe3) {
  StampedPose a, b;
  a.stamp_s = 10;
  b.stamp_s = 11;
  b.T_world_lidar = Eigen::Translation3d(2, 0, 0) * Eigen::AngleAxisd(0.4, Vector3d::UnitZ());
  const TrajectoryInterpolator t({a, b});
  const Eigen::Isometry3d mid = t.At(10.5);
  EXPECT_NEAR((mid.translation() - Vector3d(1, 0, 0)).norm(), 0, 1e-12);
  EXPECT_NEAR(Eigen::AngleAxisd(mid.linear()).angle(), 0.2, 1e-12);
  const Eigen::Isometry3d after = t.At(11.5);  // the last segment's velocity, carried on
  EXPECT_NEAR((after.translation() - Vector3d(3, 0, 0)).norm(), 0, 1e-12);
  EXPECT_NEAR(Eigen::AngleAxisd(after.linear()).angle(), 0.6, 1e-9);
}

// A 30 s walk through a simulated ship, turning the head briskly (rotation
// dominates the distortion), and a noise-free lidar.
struct BriskWalk {
  explicit BriskWalk(uint64_t seed)
      : layout(sim::GenerateShip({}, seed)), walk(sim::Walk::Plan(layout.tour, Options(), seed)) {
    lidar.range_noise_m = 0.0;
    lidar.outlier_share = 0.0;
    lidar.mixed_pixel_share = 0.0;
  }
  static sim::WalkOptions Options() {
    sim::WalkOptions o;
    o.duration_s = 30;
    o.look_around_rad = 0.6;
    return o;
  }
  sim::ShipLayout layout;
  sim::Walk walk;
  sim::LidarModel lidar;
};

// Frames of a walking rig: deskewed with the (true) trajectory they land on the
// surfaces; left as they are, the motion smears them.
TEST(DeskewTest, RemovesTheMotionDistortionOfSimulatedFrames) {
  const BriskWalk w(3);
  std::vector<StampedPose> poses;
  for (int k = 0; k < 250; ++k)
    poses.push_back({w.walk.start_s() + 0.1 * k, w.walk.PoseAt(w.walk.start_s() + 0.1 * k)});
  const TrajectoryInterpolator traj(poses);
  double skewed = 0, deskewed = 0;
  size_t n = 0;
  for (int k = 20; k < 240; k += 20) {
    const sim::LidarFrame f =
        sim::ScanFrame(w.layout.scene, w.walk, w.lidar, k, poses[k].stamp_s, 3);
    PointCloud cloud = f.cloud;
    reconstruction::DeskewFrame(cloud, poses[k].stamp_s, traj);
    for (size_t i = 0; i < cloud.size(); i += 7) {
      auto d = [&](const Vector3f& p) {
        const auto s =
            w.layout.scene.NearestSurface(poses[k].T_world_lidar * p.cast<double>(), 1.0);
        return s ? s->distance_m : 1.0;
      };
      skewed += d(f.cloud.xyz_m[i]);
      deskewed += d(cloud.xyz_m[i]);
      ++n;
    }
  }
  skewed /= n;
  deskewed /= n;
  EXPECT_LT(deskewed, 0.002) << "noise-free returns, deskewed: mean distance to the surface";
  EXPECT_GT(skewed, 3 * deskewed) << "skewed " << skewed << " deskewed " << deskewed;
}

// Deskewing from the IMU (noise and bias as the simulator gives them) and
// two earlier poses with a few millimetres of jitter, as refined poses have:
// the frames land on the surfaces, where a constant velocity between the
// jittered poses bends them (a walker's velocity changes within a step).
TEST(DeskewTest, ImuMotionDeskewsBetterThanJitteredPoses) {
  const BriskWalk w(4);
  std::vector<reconstruction::ImuMotionSample> imu;
  for (const sim::ImuSample& s : sim::SimulateImu(w.walk, {}, 4))
    imu.push_back({s.stamp_s, s.gyro_rad_s, s.accel_mps2});
  sim::Rng rng(11);
  auto jittered = [&](double t) {
    Eigen::Isometry3d T = w.walk.PoseAt(t);
    T.translation() += 0.003 * Vector3d(rng.Normal(), rng.Normal(), rng.Normal());
    return StampedPose{t, T};
  };
  double by_imu = 0, by_poses = 0;
  size_t n = 0;
  for (int k = 20; k < 240; k += 20) {
    const double t = w.walk.start_s() + 0.1 * k;
    const sim::LidarFrame f = sim::ScanFrame(w.layout.scene, w.walk, w.lidar, k, t, 4);
    const StampedPose a = jittered(t - 0.4), b = jittered(t - 0.1), guess = jittered(t);
    std::optional<TrajectoryInterpolator> motion =
        reconstruction::ImuFrameMotion(imu, a, b, t, 0.101);
    ASSERT_TRUE(motion.has_value()) << "the IMU covers frame " << k;
    PointCloud with_imu = f.cloud, with_poses = f.cloud;
    reconstruction::DeskewFrame(with_imu, t, *motion);
    reconstruction::DeskewFrame(with_poses, t, TrajectoryInterpolator({b, guess}));
    const Eigen::Isometry3d T = w.walk.PoseAt(t);
    auto d = [&](const Vector3f& p) {
      const auto s = w.layout.scene.NearestSurface(T * p.cast<double>(), 1.0);
      return s ? s->distance_m : 1.0;
    };
    for (size_t i = 0; i < f.cloud.size(); i += 7, ++n) {
      by_imu += d(with_imu.xyz_m[i]);
      by_poses += d(with_poses.xyz_m[i]);
    }
  }
  by_imu /= n;
  by_poses /= n;
  EXPECT_LT(by_imu, 0.002)
      << "noise-free returns deskewed by the IMU: mean distance to the surface";
  EXPECT_GT(by_poses, 2 * by_imu) << "poses " << by_poses << " IMU " << by_imu;
  // Not covered: no motion, so the caller falls back to the trajectory.
  EXPECT_FALSE(reconstruction::ImuFrameMotion(imu, jittered(w.walk.end_s() - 0.3),
                                              jittered(w.walk.end_s() - 0.2), w.walk.end_s(), 0.1)
                   .has_value());
  EXPECT_FALSE(reconstruction::ImuFrameMotion(imu, jittered(w.walk.start_s() + 2),
                                              jittered(w.walk.start_s() + 1), w.walk.start_s() + 3,
                                              0.1)
                   .has_value())
      << "poses out of order";
}

// A simulated frame registered to the map made of its neighbours comes back to
// its true pose from a perturbed guess; a wild guess is rejected.
// Frames of a 20 s simulated walk with their true poses, deskewed with the
// true motion: GICP alone is scored.
struct RefineWalk {
  RefineWalk()
      : layout(sim::GenerateShip({}, 5)), walk(sim::Walk::Plan(layout.tour, Options(), 5)) {}
  static sim::WalkOptions Options() {
    sim::WalkOptions o;
    o.duration_s = 20;
    return o;
  }
  std::pair<PointCloud, Eigen::Isometry3d> Frame(int k) const {
    const double t = walk.start_s() + 0.1 * k;
    std::vector<StampedPose> around;
    for (int j = -2; j <= 12; ++j) around.push_back({t + 0.01 * j, walk.PoseAt(t + 0.01 * j)});
    PointCloud cloud = sim::ScanFrame(layout.scene, walk, sim::LidarModel{}, k, t, 5).cloud;
    reconstruction::DeskewFrame(cloud, t, TrajectoryInterpolator(around));
    return {cloud, walk.PoseAt(t)};
  }
  sim::ShipLayout layout;
  sim::Walk walk;
};

TEST(RefineTest, RecoversAPerturbedPoseAndRejectsAWildOne) {
  const RefineWalk w;
  reconstruction::LocalMapRefiner refiner({});
  for (int k : {10, 20, 30, 40}) {  // the map: frames around it at their true poses
    auto [cloud, pose] = w.Frame(k);
    refiner.Insert(cloud, pose);
  }
  auto [cloud, truth] = w.Frame(25);
  Eigen::Isometry3d guess = truth;
  guess.pretranslate(Vector3d(0.06, -0.04, 0.03));
  guess.rotate(Eigen::AngleAxisd(0.02, Vector3d(0.3, 0.2, 1).normalized()));
  const reconstruction::RefineResult fit = refiner.Refine(cloud, guess);
  ASSERT_TRUE(fit.accepted);
  EXPECT_LT((fit.T_world_lidar.translation() - truth.translation()).norm(), 0.01);
  EXPECT_LT(Eigen::AngleAxisd(fit.T_world_lidar.linear().transpose() * truth.linear()).angle(),
            0.002);
  EXPECT_GT(fit.inlier_share, 0.5);
  Eigen::Isometry3d wild = truth;
  wild.pretranslate(Vector3d(3, 2, 0));
  const reconstruction::RefineResult bad = refiner.Refine(cloud, wild);
  EXPECT_FALSE(bad.accepted);
  EXPECT_TRUE(bad.T_world_lidar.isApprox(wild)) << "a rejected fit returns the guess";
}

// The fit's sums run in chunks fixed whatever the thread count: one thread
// and two give the same pose, to the last bit.
TEST(RefineTest, TheFitIsTheSameOnAnyThreadCount) {
  const RefineWalk w;
  reconstruction::LocalMapRefiner refiner({});
  for (int k : {10, 20, 30, 40}) {
    auto [cloud, pose] = w.Frame(k);
    refiner.Insert(cloud, pose);
  }
  auto [cloud, truth] = w.Frame(25);
  Eigen::Isometry3d guess = truth;
  guess.pretranslate(Vector3d(0.06, -0.04, 0.03));
  reconstruction::RefineResult fits[2];
  for (int threads : {1, 2})
    tbb::task_arena(threads).execute([&] { fits[threads - 1] = refiner.Refine(cloud, guess); });
  ASSERT_TRUE(fits[0].accepted);
  EXPECT_GT(fits[0].iterations, 1);
  EXPECT_EQ(fits[0].iterations, fits[1].iterations);
  EXPECT_TRUE(fits[0].T_world_lidar.matrix() == fits[1].T_world_lidar.matrix());
  EXPECT_EQ(fits[0].rms_residual_m, fits[1].rms_residual_m);
}

// A map of the last 2 frames, after 4 were inserted, is the map of those 2:
// the same voxels and the same fit; the whole history gives another fit.
TEST(RefineTest, AWindowedMapForgetsItsOldestFrames) {
  const RefineWalk w;
  reconstruction::RefineOptions windowed;
  windowed.map_window_frames = 2;
  reconstruction::RefineOptions all = windowed;
  all.map_window_frames = 0;
  reconstruction::LocalMapRefiner slid(windowed), last_two(windowed), whole(all);
  for (int k : {10, 20, 30, 40}) {
    auto [cloud, pose] = w.Frame(k);
    slid.Insert(cloud, pose);
    whole.Insert(cloud, pose);
    if (k >= 30) last_two.Insert(cloud, pose);
  }
  EXPECT_EQ(slid.voxel_count(), last_two.voxel_count());
  EXPECT_LT(slid.voxel_count(), whole.voxel_count());
  auto [cloud, truth] = w.Frame(35);
  Eigen::Isometry3d guess = truth;
  guess.pretranslate(Vector3d(0.05, 0.03, -0.02));
  const reconstruction::RefineResult a = slid.Refine(cloud, guess),
                                     b = last_two.Refine(cloud, guess),
                                     c = whole.Refine(cloud, guess);
  ASSERT_TRUE(a.accepted && b.accepted && c.accepted);
  EXPECT_LT((a.T_world_lidar.translation() - b.T_world_lidar.translation()).norm(), 1e-6);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_GT((a.T_world_lidar.translation() - c.T_world_lidar.translation()).norm(), 1e-6);
}

// The corner of a box, 1 m each way, off the voxel grid's planes: floor
// z = 0 and walls x = 0 and y = 0 moved by `at`, sampled at random with these
// densities, points per m^2.
PointCloud Corner(double floor_per_m2, double wall_per_m2, uint64_t seed) {
  const Vector3f at(0.11f, 0.13f, 0.07f);
  sim::Rng rng(seed);
  PointCloud c;
  for (int i = 0; i < int(floor_per_m2); ++i)
    c.xyz_m.push_back(at + Vector3f(float(rng.Uniform(0, 1)), float(rng.Uniform(0, 1)), 0));
  for (int i = 0; i < int(wall_per_m2); ++i) {
    c.xyz_m.push_back(at + Vector3f(0, float(rng.Uniform(0, 1)), float(rng.Uniform(0, 1))));
    c.xyz_m.push_back(at + Vector3f(float(rng.Uniform(0, 1)), 0, float(rng.Uniform(0, 1))));
  }
  return c;
}

// A map frame that saw the floor close up and the walls from afar (16 times
// denser on the floor), against one that saw all three evenly: the voxels
// along the edges hold two faces, and their means follow the denser one. A
// frame registered from its true pose must land where it lands on the even
// map. With the map's frames thinned to 5 cm cells it does; with every point
// the floor pulls it down. The default 10 cm cells (the best on the `ship`
// walk, where smaller ones leave noisier voxels) still mix the two faces in
// the cells along the edges, and take off a third of the pull.
TEST(RefineTest, HowDenselyTheMapSawEachFaceDoesNotMoveTheFit) {
  const PointCloud even = Corner(2500, 2500, 1), uneven = Corner(40000, 2500, 1);
  const PointCloud frame = Corner(2500, 2500, 2);
  auto pull = [&](double cell_m) {
    auto fit = [&](const PointCloud& map_frame) -> Vector3d {
      reconstruction::RefineOptions o;
      o.map_cell_m = cell_m;
      reconstruction::LocalMapRefiner refiner(o);
      refiner.Insert(map_frame, Eigen::Isometry3d::Identity());
      const reconstruction::RefineResult r = refiner.Refine(frame, Eigen::Isometry3d::Identity());
      EXPECT_TRUE(r.accepted);
      return r.T_world_lidar.translation();
    };
    return (fit(uneven) - fit(even)).norm();
  };
  const double fine = pull(0.05), by_default = pull(reconstruction::RefineOptions{}.map_cell_m),
               every_point = pull(0);
  EXPECT_LT(fine, 0.002);
  EXPECT_GT(every_point, 0.008);
  EXPECT_LT(by_default, 0.8 * every_point);
}

// A deck plate 2 cm thick, its top at z = 0.07, with walls x = 0.11 and
// y = 0.13 above it (seen with the top) and below it (with the bottom):
// `per_m2` random points per m^2 on each face asked for, in the frame of a
// sensor at `sensor`.
PointCloud Plate(bool top, bool bottom, const Vector3d& sensor, uint64_t seed, int per_m2 = 2500) {
  const Vector3d at(0.11, 0.13, 0.07);
  sim::Rng rng(seed);
  PointCloud c;
  auto add = [&](const Vector3d& p) { c.xyz_m.push_back((at + p - sensor).cast<float>()); };
  for (int i = 0; i < per_m2; ++i) {
    const double u = rng.Uniform(0, 1), v = rng.Uniform(0, 1), h = rng.Uniform(0, 1);
    if (top) add({u, v, 0}), add({0, u, h}), add({u, 0, h});
    if (bottom) add({u, v, -0.02}), add({0, u, -0.02 - h}), add({u, 0, -0.02 - h});
  }
  return c;
}

// The map saw the plate's top from above and its bottom from below; a frame
// that sees the bottom registers from its true pose. One distribution per
// voxel mixes the two faces and pulls the frame up toward the top; one per
// side keeps them apart.
TEST(RefineTest, APlateSeenFromBothSidesKeepsItsFacesApart) {
  const Vector3d above(0.6, 0.6, 0.9), below(0.6, 0.6, -0.7);
  const PointCloud frame = Plate(false, true, below, 3);
  auto error = [&](int faces) {
    reconstruction::RefineOptions o;
    o.map_faces = faces;
    reconstruction::LocalMapRefiner refiner(o);
    refiner.Insert(Plate(true, false, above, 1), Eigen::Isometry3d(Eigen::Translation3d(above)));
    refiner.Insert(Plate(false, true, below, 2), Eigen::Isometry3d(Eigen::Translation3d(below)));
    const reconstruction::RefineResult r =
        refiner.Refine(frame, Eigen::Isometry3d(Eigen::Translation3d(below)));
    EXPECT_TRUE(r.accepted);
    return (r.T_world_lidar.translation() - below).norm();
  };
  const double mixed = error(1), apart = error(2);
  // A map that saw only the top still matches the frame's bottom face (a
  // third of its points: the walls below are not in that map).
  reconstruction::LocalMapRefiner top_only({});
  top_only.Insert(Plate(true, false, above, 1), Eigen::Isometry3d(Eigen::Translation3d(above)));
  const reconstruction::RefineResult r =
      top_only.Refine(frame, Eigen::Isometry3d(Eigen::Translation3d(below)));
  EXPECT_TRUE(r.accepted);
  EXPECT_GT(r.inlier_share, 0.3);
  std::cout << "plate: " << mixed * 1e3 << " mm mixed, " << apart * 1e3 << " mm apart\n";
  EXPECT_GT(mixed, 0.006);
  EXPECT_LT(apart, 0.003);
}

// A map of one sparse frame (150 points per m^2: about 9 returns in 4 cells
// per voxel of a face) registers the next: distributions count returns, so
// thinning the map's frames to cell means leaves it enough of them. Counting
// cell means, 29 % of the frame matched and the fit was rejected.
TEST(RefineTest, AMapOfOneSparseFrameRegistersTheNext) {
  const Vector3d above(0.6, 0.6, 0.9);
  reconstruction::LocalMapRefiner refiner({});
  refiner.Insert(Plate(true, false, above, 1, 150), Eigen::Isometry3d(Eigen::Translation3d(above)));
  Eigen::Isometry3d guess(Eigen::Translation3d(above + Vector3d(0.02, -0.015, 0.01)));
  const reconstruction::RefineResult r = refiner.Refine(Plate(true, false, above, 4, 150), guess);
  ASSERT_TRUE(r.accepted);
  EXPECT_GT(r.inlier_share, 0.5);
  EXPECT_LT((r.T_world_lidar.translation() - above).norm(), 0.008);
}

// A noisy plane crossing outer-voxel borders.
PointCloud NoisyPlane(double sigma, uint64_t seed, double spacing = 0.02) {
  sim::Rng rng(seed);
  PointCloud c;
  for (double x = 0.1; x < 2.4; x += spacing)
    for (double y = 0.1; y < 1.9; y += spacing)
      c.xyz_m.emplace_back(float(x + rng.Uniform(-0.004, 0.004)),
                           float(y + rng.Uniform(-0.004, 0.004)),
                           float(0.73 + sigma * rng.Normal()));
  return c;
}

double RmsZ(const PointCloud& c, double z0) {
  double s = 0;
  for (const Vector3f& p : c.xyz_m) s += (p.z() - z0) * (p.z() - z0);
  return std::sqrt(s / c.size());
}

double MedianNearestNeighbour(const PointCloud& c) {
  std::vector<double> d;
  for (size_t i = 0; i < c.size(); i += 13) {
    double best = 1e9;
    for (size_t j = 0; j < c.size(); ++j)
      if (j != i) best = std::min(best, double((c.xyz_m[j] - c.xyz_m[i]).norm()));
    d.push_back(best);
  }
  std::sort(d.begin(), d.end());
  return d[d.size() / 2];
}

TEST(DenoiseTest, PullsAPlanesNoiseInWithoutClumpingOrSeams) {
  PointCloud c = NoisyPlane(0.012, 1);
  const double before = RmsZ(c, 0.73), nn_before = MedianNearestNeighbour(c);
  reconstruction::DenoiseOptions o;
  Result<reconstruction::DenoiseStats> s = reconstruction::DenoiseByDensityGradient(c, o);
  ASSERT_TRUE(s.ok()) << s.status().message();
  EXPECT_EQ(s->outer_voxels, 20u);  // 2.3 x 1.8 m in 0.5 m voxels
  const double after = RmsZ(c, 0.73);
  // 15 % less noise (measured): points where the density's curvature
  // along the plane reaches a quarter of that across it stay put ridge_ratio.
  EXPECT_LT(after, 0.87 * before) << "before " << before << " after " << after;
  // Spacing: the target is within 25 % of the raw spacing; this guards
  // against collapse into clusters (measured here: 19.5 -> 17.9 mm).
  EXPECT_GT(MedianNearestNeighbour(c), 0.5 * nn_before) << "no collapse into clusters";
  // Near the outer-voxel borders (x = 0.5, 1.0, ...) as good as inside them.
  PointCloud border, inside;
  for (const Vector3f& p : c.xyz_m) {
    const double f = std::fmod(double(p.x()), 0.5);
    (f < 0.03 || f > 0.47 ? border : inside).xyz_m.push_back(p);
  }
  EXPECT_LT(RmsZ(border, 0.73), 1.2 * RmsZ(inside, 0.73));
}

// Returns pile up where frames overlap: a plane whose left half holds points
// of 10 returns each. Points move across the plane, not along it towards the
// heavy half; the seed's plain gradient drags them along.
TEST(DenoiseTest, UnevenSamplingDoesNotDragPointsAlongTheSurface) {
  const PointCloud noisy = NoisyPlane(0.012, 3);
  PointCloud weighted = noisy;
  weighted.count.resize(weighted.size());
  for (size_t i = 0; i < weighted.size(); ++i)
    weighted.count[i] = weighted.xyz_m[i].x() < 1.15f ? 10 : 1;
  auto along = [&](bool across_only) {
    PointCloud c = weighted;
    reconstruction::DenoiseOptions o;
    o.across_surface_only = across_only;
    EXPECT_TRUE(reconstruction::DenoiseByDensityGradient(c, o).ok());
    // Mean shift towards the heavy half, of the light points within 5 cm of it.
    double s = 0;
    size_t n = 0;
    for (size_t i = 0; i < c.size(); ++i)
      if (noisy.xyz_m[i].x() >= 1.15f && noisy.xyz_m[i].x() < 1.20f) {
        s += noisy.xyz_m[i].x() - c.xyz_m[i].x();
        ++n;
      }
    return std::pair(s / double(n), RmsZ(c, 0.73));
  };
  const auto [across_m, across_rms] = along(true);
  const auto [plain_m, plain_rms] = along(false);
  EXPECT_LT(std::abs(across_m), 0.0015) << "drift towards the heavy half, across only";
  EXPECT_GT(plain_m, 4 * std::abs(across_m))
      << "the plain gradient drags them: " << plain_m << " m, across only " << across_m << " m";
  EXPECT_LT(across_rms, 0.9 * RmsZ(noisy, 0.73)) << "the noise is still pulled in (0.89 measured)";
}

// A sparse surface 5 cm from a dense one (a stiffener's flange seen once
// beside a plate seen by every frame): its points stay on their own ridge, and
// none reaches the dense one, even with a reach beyond the gap. The density
// along a path is its model at the start, which peaks on the point's own
// surface; summed afresh at each step, the density led points across the gap
// with a 6 cm reach (152 of 10,350).
TEST(DenoiseTest, ASparseSurfaceBesideADenseOneKeepsItsPoints) {
  const double gap_m = 0.05;
  const PointCloud dense = NoisyPlane(0.006, 5), sparse = NoisyPlane(0.006, 6);
  PointCloud c = dense;
  c.count.assign(dense.size(), 8);
  for (const Vector3f& p : sparse.xyz_m)
    c.xyz_m.emplace_back(p.x(), p.y(), p.z() + float(gap_m)), c.count.push_back(1);
  // The sparse points that crossed to the dense side, and their RMS distance
  // from their own plane.
  auto run = [&](double max_shift_m) {
    PointCloud d = c;
    reconstruction::DenoiseOptions o;
    o.max_shift_m = max_shift_m;
    EXPECT_TRUE(reconstruction::DenoiseByDensityGradient(d, o).ok());
    size_t crossed = 0;
    double s = 0;
    for (size_t i = 0; i < d.size(); ++i) {
      EXPECT_LE((d.xyz_m[i] - c.xyz_m[i]).norm(), max_shift_m + 1e-6) << "moved beyond the reach";
      if (i < dense.size()) continue;
      crossed += d.xyz_m[i].z() < 0.73f + float(gap_m / 2);
      s += std::pow(d.xyz_m[i].z() - (0.73 + gap_m), 2);
    }
    return std::pair(crossed, std::sqrt(s / double(sparse.size())));
  };
  const double before_rms = RmsZ(sparse, 0.73);
  const auto [crossed, rms] = run(reconstruction::DenoiseOptions{}.max_shift_m);
  EXPECT_EQ(crossed, 0u) << "sparse points pulled onto the dense plane";
  EXPECT_LT(rms, before_rms) << "the sparse plane spread (5.78 mm measured, 5.96 before)";
  EXPECT_EQ(run(0.06).first, 0u) << "with a 6 cm reach";
}

// A stray return kilometres away on every axis spreads the outer voxels'
// box past what a 32-bit number holds: the voxels are ranked by key instead,
// and the plane comes out as without it.
TEST(DenoiseTest, AStrayPointFarAwayChangesNothingElse) {
  PointCloud plane = NoisyPlane(0.01, 5);
  PointCloud stray = plane;
  stray.xyz_m.emplace_back(4000.0f, -4000.0f, 4000.0f);
  ASSERT_TRUE(reconstruction::DenoiseByDensityGradient(plane, {}).ok());
  Result<reconstruction::DenoiseStats> s = reconstruction::DenoiseByDensityGradient(stray, {});
  ASSERT_TRUE(s.ok()) << s.status().message();
  ASSERT_EQ(stray.size(), plane.size() + 1);
  EXPECT_EQ(stray.xyz_m.back(), Vector3f(4000.0f, -4000.0f, 4000.0f));
  stray.xyz_m.pop_back();
  EXPECT_EQ(stray.xyz_m, plane.xyz_m);
  EXPECT_GT(s->moved, plane.size() / 10);
}

TEST(DenoiseTest, RefusesBadOptions) {
  PointCloud c = NoisyPlane(0.01, 2);
  reconstruction::DenoiseOptions o;
  o.inner_voxel_m = 0.03;  // 0.5 is no multiple of it
  EXPECT_EQ(reconstruction::DenoiseByDensityGradient(c, o).status().code(),
            StatusCode::kInvalidArgument);
  o = {};
  o.gaussian_window = 12;
  EXPECT_EQ(reconstruction::DenoiseByDensityGradient(c, o).status().code(),
            StatusCode::kInvalidArgument);
}

// A point that is not finite, or beyond the voxel keys' reach at the 1 cm
// cells, is refused by name and the cloud left as it was; one just inside the
// reach (within float rounding of it) is not refused.
TEST(DenoiseTest, RefusesPointsNotFiniteOrBeyondTheKeyRange) {
  const PointCloud plane = NoisyPlane(0.01, 2);
  const float reach_m = float((kVoxelKeyHalf - 2) * 0.01);  // 10,485.74 m
  const std::pair<Vector3f, const char*> bad[] = {
      {{std::numeric_limits<float>::quiet_NaN(), 0, 0}, "not finite"},
      {{0, std::numeric_limits<float>::infinity(), 0}, "not finite"},
      {{0, 0, -1.001f * reach_m}, "outside the voxel key range"}};
  for (const auto& [point, message] : bad) {
    PointCloud c = plane;
    c.xyz_m[c.size() / 2] = point;
    const PointCloud before = c;
    for (const Status& s : {reconstruction::DenoiseByDensityGradient(c, {}).status(),
                            reconstruction::RemoveStatisticalOutliers(c, {}).status()}) {
      EXPECT_FALSE(s.ok());
      EXPECT_NE(s.message().find(message), std::string::npos) << s.message();
    }
    for (size_t i = 0; i < c.size(); ++i)  // NaN != NaN: compare the bits
      EXPECT_EQ(std::memcmp(c.xyz_m[i].data(), before.xyz_m[i].data(), sizeof(Vector3f)), 0) << i;
  }
  PointCloud edge = plane;
  edge.xyz_m.emplace_back(reach_m - 0.004f, 0, 0);
  EXPECT_TRUE(reconstruction::RemoveStatisticalOutliers(edge, {}).ok());
}

// A cancel part way through returns CANCELLED and leaves the cloud as it was:
// the denoiser applies its moves, and the outlier removal its removals, only
// once every point is done.
TEST(DenoiseTest, CancelledPartWayLeavesTheCloudAsItWas) {
  const PointCloud before = NoisyPlane(0.01, 4);
  std::atomic<int> checks{0};  // asked from TBB's workers
  const Interrupter cancel_soon{.is_cancelled = [&] { return ++checks > 3; }, .on_progress = {}};
  PointCloud c = before;
  EXPECT_EQ(reconstruction::DenoiseByDensityGradient(c, {}, cancel_soon).status().code(),
            StatusCode::kCancelled);
  EXPECT_GT(checks, 3) << "work began before the cancel";
  EXPECT_EQ(c.xyz_m, before.xyz_m);
  checks = 0;
  EXPECT_EQ(reconstruction::RemoveStatisticalOutliers(c, {}, cancel_soon).status().code(),
            StatusCode::kCancelled);
  EXPECT_EQ(c.xyz_m, before.xyz_m);
  ASSERT_TRUE(
      reconstruction::DenoiseByDensityGradient(c, {}).ok());  // and the same cloud still denoises
  EXPECT_NE(c.xyz_m, before.xyz_m);
}

// Checks RemoveStatisticalOutliers on `c` against brute-force kNN, its
// threshold from the mean distances of every `step`-th point; every point
// farther than 9 cm from the plane z = 0.73 was planted and must go.
void ExpectBruteForceOutliers(PointCloud c, int step) {
  reconstruction::OutlierOptions o;
  o.statistics_step = step;
  // Brute force: mean distance to the k nearest within the radius, missing ones at the radius.
  std::vector<double> mean(c.size());
  for (size_t i = 0; i < c.size(); ++i) {
    std::vector<double> d;
    for (size_t j = 0; j < c.size(); ++j)
      if (j != i) {
        const double v = (c.xyz_m[j] - c.xyz_m[i]).norm();
        if (v <= o.search_radius_m) d.push_back(v);
      }
    std::sort(d.begin(), d.end());
    double s = 0;
    for (int k = 0; k < o.k; ++k) s += k < int(d.size()) ? d[k] : o.search_radius_m;
    mean[i] = s / o.k;
  }
  double mu = 0, m2 = 0, sampled = 0;
  for (size_t i = 0; i < c.size(); i += size_t(step))
    mu += mean[i], m2 += mean[i] * mean[i], ++sampled;
  mu /= sampled;
  const double threshold = mu + o.std_ratio * std::sqrt(m2 / sampled - mu * mu);
  std::vector<Vector3f> expect;
  for (size_t i = 0; i < c.size(); ++i)
    if (mean[i] <= threshold) expect.push_back(c.xyz_m[i]);
  const size_t planted_kept = std::count_if(expect.begin(), expect.end(), [](const Vector3f& p) {
    return std::abs(p.z() - 0.73) > 0.09;
  });
  Result<reconstruction::OutlierStats> s = reconstruction::RemoveStatisticalOutliers(c, o);
  ASSERT_TRUE(s.ok());
  EXPECT_NEAR(s->threshold_m, threshold, 1e-5);
  EXPECT_EQ(s->sampled, uint64_t(sampled));
  ASSERT_EQ(c.size(), expect.size());
  for (size_t i = 0; i < c.size(); ++i) EXPECT_EQ(c.xyz_m[i], expect[i]) << i;
  EXPECT_EQ(planted_kept, 0u) << "every planted outlier is removed";
}

PointCloud WithSpuriousReturns(PointCloud c, double x_max, double y_max) {
  sim::Rng rng(9);
  for (int i = 0; i < 60; ++i)  // above and below the plane
    c.xyz_m.emplace_back(float(rng.Uniform(0, x_max)), float(rng.Uniform(0, y_max)),
                         float(0.73 + (rng.Chance(0.5) ? 1 : -1) * rng.Uniform(0.1, 0.6)));
  return c;
}

// Every point's statistics, as PCL; and a sample's, where most points are
// kept on a count of the neighbours within the threshold.
TEST(OutlierTest, RemovesExactlyWhatBruteForceKnnSays) {
  const PointCloud c = WithSpuriousReturns(NoisyPlane(0.005, 3, 0.03), 2.5, 2);
  ExpectBruteForceOutliers(c, 1);
  ExpectBruteForceOutliers(c, 8);
}

// A plane thinning out along x: many points have about k others within the
// threshold, where keeping a whole cell at once on too few would show (with
// the nearest of a cell's box faces for its farthest, 6 points too many stay).
// With a sample, as the marking pass runs only then.
TEST(OutlierTest, AThinningCloudLosesExactlyWhatBruteForceSays) {
  sim::Rng rng(21);
  PointCloud c;
  for (int i = 0; i < 12000; ++i) {
    const double u = rng.Uniform();
    c.xyz_m.emplace_back(float(0.1 + 2.3 * u * u * u), float(rng.Uniform(0.1, 1.1)),
                         float(0.73 + 0.003 * rng.Normal()));
  }
  ExpectBruteForceOutliers(c, 8);
}

// Outliers all through the cloud, not only at its end: every attribute a
// kept point has stays with it, in the cloud's order, whichever chunk of the
// cloud it moves down from.
TEST(OutlierTest, KeptPointsKeepTheirAttributesInOrder) {
  const PointCloud plane = NoisyPlane(0.005, 5, 0.03);
  sim::Rng rng(31);
  PointCloud c;
  for (const Vector3f& p : plane.xyz_m) {
    c.xyz_m.push_back(p);
    if (rng.Chance(0.02))  // a spurious return next to it in the cloud's order
      c.xyz_m.emplace_back(p.x(), p.y(), float(0.73 + (rng.Chance(0.5) ? 1 : -1) * 0.4));
  }
  const size_t n = c.size();
  for (size_t i = 0; i < n; ++i) {
    c.intensity.push_back(float(i));
    c.t_s.push_back(1e-3f * float(i));
    c.count.push_back(uint32_t(i));
    c.normal.emplace_back(float(i), 0.0f, 1.0f);
    c.rgb.push_back({uint8_t(i), uint8_t(i >> 8), uint8_t(i >> 16)});
    c.label.push_back(uint16_t(i));
    c.label_confidence.push_back(float(i) / float(n));
  }
  const PointCloud before = c;
  Result<reconstruction::OutlierStats> s = reconstruction::RemoveStatisticalOutliers(c, {});
  ASSERT_TRUE(s.ok());
  EXPECT_GT(s->removed, n / 100) << "the spurious returns go";
  ASSERT_EQ(c.size(), n - s->removed);
  for (const auto* a : {&c.intensity, &c.t_s, &c.label_confidence}) ASSERT_EQ(a->size(), c.size());
  ASSERT_EQ(c.count.size(), c.size());
  ASSERT_EQ(c.normal.size(), c.size());
  ASSERT_EQ(c.rgb.size(), c.size());
  ASSERT_EQ(c.label.size(), c.size());
  for (size_t j = 0; j < c.size(); ++j) {
    const size_t i = c.count[j];
    if (j > 0) {
      ASSERT_LT(c.count[j - 1], i) << "the cloud's order";
    }
    ASSERT_EQ(c.xyz_m[j], before.xyz_m[i]);
    EXPECT_EQ(c.intensity[j], before.intensity[i]);
    EXPECT_EQ(c.t_s[j], before.t_s[i]);
    EXPECT_EQ(c.normal[j], before.normal[i]);
    EXPECT_EQ(c.rgb[j], before.rgb[i]);
    EXPECT_EQ(c.label[j], before.label[i]);
    EXPECT_EQ(c.label_confidence[j], before.label_confidence[i]);
    EXPECT_LT(std::abs(c.xyz_m[j].z() - 0.73f), 0.2f) << "a spurious return stayed";
  }
}

TEST(OutlierTest, RejectsAStatisticsStepBelowOne) {
  PointCloud c = NoisyPlane(0.01, 2);
  const size_t before = c.size();
  reconstruction::OutlierOptions o;
  o.statistics_step = 0;
  EXPECT_EQ(reconstruction::RemoveStatisticalOutliers(c, o).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(c.size(), before);
}

// 5 mm spacing puts ~100 points in a 5 cm cell: the search switches to finer
// cells and must still find exactly the k nearest.
TEST(OutlierTest, DenseCloudsUseFinerCellsWithTheSameAnswer) {
  PointCloud dense = NoisyPlane(0.002, 4, 0.005);
  PointCloud patch;
  for (const Vector3f& p : dense.xyz_m)
    if (p.x() < 0.6f && p.y() < 0.6f) patch.xyz_m.push_back(p);
  ASSERT_GT(patch.size(), 10000u);
  ExpectBruteForceOutliers(WithSpuriousReturns(patch, 0.6, 0.6), 5);
}

// Where the CPU has AVX-512, the denoiser and the neighbour search run their
// intrinsic forms; the vectorised forms (the only ones elsewhere) must agree:
// the same outliers to the bit, the same points moved to 10 um but for a few
// that a rounding puts a step apart at a threshold.
TEST(DenoiseTest, TheAvx512AndTheVectorisedFormsAgree) {
  PointCloud noisy = WithSpuriousReturns(NoisyPlane(0.012, 6), 2.3, 1.8);
  noisy.count.assign(noisy.size(), 1);
  for (size_t i = 0; i < noisy.size(); i += 3) noisy.count[i] = 4;  // returns merged
  struct Run {
    PointCloud denoised, kept;
    reconstruction::DenoiseStats denoise;
    reconstruction::OutlierStats outliers;
  };
  auto run = [&](bool avx512) {
    Avx512Allowed() = avx512;
    Run r{noisy, noisy, {}, {}};
    Result<reconstruction::DenoiseStats> d =
        reconstruction::DenoiseByDensityGradient(r.denoised, {});
    Result<reconstruction::OutlierStats> o = reconstruction::RemoveStatisticalOutliers(r.kept, {});
    Avx512Allowed() = true;
    EXPECT_TRUE(d.ok() && o.ok());
    if (d.ok()) r.denoise = *d;
    if (o.ok()) r.outliers = *o;
    return r;
  };
  const Run fast = run(true), plain = run(false);
  EXPECT_EQ(fast.outliers.removed, plain.outliers.removed);
  EXPECT_EQ(fast.outliers.threshold_m, plain.outliers.threshold_m);
  EXPECT_TRUE(fast.kept.xyz_m == plain.kept.xyz_m);
  ASSERT_GT(plain.denoise.moved, noisy.size() / 10) << "the test moves points";
  EXPECT_NEAR(double(fast.denoise.moved), double(plain.denoise.moved),
              0.005 * double(plain.denoise.moved));
  size_t apart = 0;
  for (size_t i = 0; i < noisy.size(); ++i)
    apart += (fast.denoised.xyz_m[i] - plain.denoised.xyz_m[i]).norm() > 1e-5f;
  EXPECT_LE(apart, noisy.size() / 200) << apart << " of " << noisy.size();
}

// Normals of a noisy plane seen from above point up, seen from below point
// down; on a sphere seen from its centre they point inwards, radially.
TEST(NormalsTest, FitTheSurfaceAndFaceTheSensor) {
  PointCloud plane = NoisyPlane(0.002, 5);  // 2 mm noise on 2 cm spacing, as after denoising
  Result<reconstruction::NormalStats> up =
      reconstruction::EstimateNormals(plane, {{1.2, 1.0, 2.5}});
  ASSERT_TRUE(up.ok()) << up.status().message();
  EXPECT_EQ(up->fitted, plane.size());
  size_t close = 0;
  for (const Vector3f& n : plane.normal) {
    EXPECT_NEAR(n.norm(), 1.0f, 1e-4f);
    close += n.z() > std::cos(5.0 * M_PI / 180);
  }
  EXPECT_GT(close, 0.95 * plane.size()) << "within 5 deg of +z";
  Result<reconstruction::NormalStats> down =
      reconstruction::EstimateNormals(plane, {{1.2, 1.0, -1.0}});
  ASSERT_TRUE(down.ok());
  for (const Vector3f& n : plane.normal) ASSERT_LT(n.z(), 0.f);

  PointCloud sphere;
  sim::Rng rng(3);
  for (int i = 0; i < 40000; ++i) {
    const Eigen::Vector3d d(rng.Normal(0, 1), rng.Normal(0, 1), rng.Normal(0, 1));
    sphere.xyz_m.push_back((2.0 * d.normalized()).cast<float>());
  }
  ASSERT_TRUE(reconstruction::EstimateNormals(sphere, {{0, 0, 0}}).ok());
  double worst = 1;
  for (size_t i = 0; i < sphere.size(); ++i)
    worst = std::min(worst, double(-sphere.normal[i].dot(sphere.xyz_m[i].normalized())));
  EXPECT_GT(worst, std::cos(3.0 * M_PI / 180)) << "every normal within 3 deg of the inward radius";
  EXPECT_FALSE(reconstruction::EstimateNormals(sphere, {}).ok()) << "no sensor position";
}

}  // namespace
}  // namespace hazmap
