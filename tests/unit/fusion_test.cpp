// Multi-view fusion on views whose answer is known: colours and labels of
// flat images seen from chosen distances and angles, and the camera model
// against the simulator's own undistortion.
#include <gtest/gtest.h>

#include <random>

#include "processing/core/camera.h"
#include "processing/fusion/fusion.h"
#include "sim/sensors.h"

namespace hazmap {
namespace {

CameraModel SimCamera() {
  const sim::CameraModel s;
  CameraModel c;
  c.width = s.width, c.height = s.height;
  c.fx = s.fx, c.fy = s.fy, c.cx = s.cx, c.cy = s.cy;
  c.k1 = s.k1, c.k2 = s.k2, c.p1 = s.p1, c.p2 = s.p2;
  c.T_lidar_camera = s.DefaultMount();
  return c;
}

TEST(CameraModelTest, ProjectsBackThePixelsTheSimulatorCastRaysThrough) {
  const CameraModel cam = SimCamera();
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(0, cam.width - 1), v(0, cam.height - 1);
  for (int i = 0; i < 500; ++i) {
    const double pu = u(rng), pv = v(rng);
    // The simulator's undistortion (fixed-point radtan inversion).
    const double xd = (pu - cam.cx) / cam.fx, yd = (pv - cam.cy) / cam.fy;
    double x = xd, y = yd;
    for (int it = 0; it < 20; ++it) {
      const double r2 = x * x + y * y, radial = 1 + cam.k1 * r2 + cam.k2 * r2 * r2;
      x = (xd - (2 * cam.p1 * x * y + cam.p2 * (r2 + 2 * x * x))) / radial;
      y = (yd - (cam.p1 * (r2 + 2 * y * y) + 2 * cam.p2 * x * y)) / radial;
    }
    const std::optional<Eigen::Vector2d> back = cam.Project(3.0 * Eigen::Vector3d(x, y, 1.0));
    ASSERT_TRUE(back.has_value());
    EXPECT_NEAR(back->x(), pu, 0.01);
    EXPECT_NEAR(back->y(), pv, 0.01);
  }
  EXPECT_FALSE(cam.Project({0, 0, -1}).has_value()) << "behind the camera";
  EXPECT_FALSE(cam.Project({10, 0, 1}).has_value()) << "outside the image";
}

// A camera looking along +z from `z_m` below the plane z = 0 (points at
// z = 0 face it square on), with a uniform image.
struct View {
  std::vector<uint8_t> rgb;
  std::vector<uint16_t> label;
  std::vector<uint8_t> conf;
  fusion::FusionImage image;
};
View Uniform(const CameraModel& cam, double distance_m, std::array<uint8_t, 3> colour,
             uint16_t label, uint8_t conf) {
  View v;
  const size_t n = size_t(cam.width) * size_t(cam.height);
  v.rgb.resize(3 * n);
  for (size_t i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) v.rgb[3 * i + c] = colour[c];
  v.label.assign(n, label);
  v.conf.assign(n, conf);
  v.image.rgb = v.rgb.data();
  v.image.label = v.label.data();
  v.image.label_confidence = v.conf.data();
  v.image.T_world_camera = Eigen::Translation3d(0, 0, -distance_m) * Eigen::Isometry3d::Identity();
  return v;
}

TEST(MultiViewFusionTest, MeanMedianWeightedMeanAndTheWeightedMode) {
  CameraModel cam;
  cam.width = 64, cam.height = 48, cam.fx = cam.fy = 50, cam.cx = 31.5, cam.cy = 23.5;
  PointCloud cloud;
  cloud.xyz_m = {{0, 0, 0}, {0.1f, 0.05f, 0}, {0, 0, 0}};
  cloud.normal.assign(3, Eigen::Vector3f(0, 0, -1));
  fusion::FusionOptions o;
  o.distance_share = 1.0;  // distance only: every view here is square on
  fusion::MultiViewFusion f(cloud, cam, o);
  // w_dist at 2.5 m is 1.0; at 7.5 m it is 0.1; at 5 m it is 0.55.
  View a = Uniform(cam, 2.5, {200, 100, 0}, 7, 255);
  View b = Uniform(cam, 7.5, {0, 0, 100}, 9, 255);
  View c = Uniform(cam, 5.0, {100, 40, 250}, 9, 255);
  const std::vector<uint32_t> seen = {0, 1};  // point 2 is never visible
  f.Add(a.image, seen);
  f.Add(b.image, seen);
  f.Add(c.image, seen);
  const fusion::FusedPoints r = f.Finish();
  ASSERT_EQ(r.views, (std::vector<uint16_t>{3, 3, 0}));
  EXPECT_EQ(r.colour_mean[0], (std::array<uint8_t, 3>{100, 47, 117}));
  EXPECT_EQ(r.colour_median[0], (std::array<uint8_t, 3>{100, 40, 100}));
  // red (1.0 * 200 + 0.1 * 0 + 0.55 * 100) / 1.65 = 154.5, blue (10 + 137.5) / 1.65 = 89.4
  EXPECT_EQ(r.colour_weighted[0], (std::array<uint8_t, 3>{155, 74, 89}));
  // Votes: class 7 has 1.0, class 9 has 0.1 + 0.55: the near view wins.
  EXPECT_EQ(r.label[0], 7);
  EXPECT_NEAR(r.label_confidence[0], 1.0 / 1.65, 1e-5);
  EXPECT_NEAR(r.label_margin[0], (1.0 - 0.65) / 1.65, 1e-5);
  EXPECT_EQ(r.label[2], 0);
  EXPECT_EQ(r.colour_mean[2], (std::array<uint8_t, 3>{0, 0, 0}));

  // Confidence scales votes: a sure far view beats an unsure near one.
  fusion::MultiViewFusion g(cloud, cam, o);
  View near = Uniform(cam, 2.5, {0, 0, 0}, 7, 25);
  View far = Uniform(cam, 5.0, {0, 0, 0}, 9, 255);
  g.Add(near.image, seen);
  g.Add(far.image, seen);
  EXPECT_EQ(g.Finish().label[0], 9);
}

TEST(MultiViewFusionTest, ObliqueViewsWeighLessAndTheReservoirKeepsAMedian) {
  CameraModel cam;
  cam.width = 32, cam.height = 32, cam.fx = cam.fy = 20, cam.cx = cam.cy = 15.5;
  PointCloud cloud;
  cloud.xyz_m = {{0, 0, 0}};
  cloud.normal = {Eigen::Vector3f(0, 0, -1)};
  fusion::FusionOptions o;
  o.distance_share = 0.0;  // angle only
  o.median_samples = 4;
  fusion::MultiViewFusion f(cloud, cam, o);
  View square = Uniform(cam, 2.5, {250, 250, 250}, 1, 255);
  View oblique = Uniform(cam, 2.5, {10, 10, 10}, 2, 255);
  // Tilted 60 degrees about x, still looking at the point: |n . z_cam| = 0.5.
  const Eigen::Isometry3d tilt(Eigen::AngleAxisd(M_PI / 3, Eigen::Vector3d::UnitX()));
  oblique.image.T_world_camera = tilt * Eigen::Translation3d(0, 0, -2.5);
  for (int k = 0; k < 3; ++k) f.Add(square.image, {0});
  for (int k = 0; k < 5; ++k) f.Add(oblique.image, {0});
  const fusion::FusedPoints r = f.Finish();
  EXPECT_EQ(r.views[0], 8);
  // (3 * 1.0 * 250 + 5 * 0.5 * 10) / 5.5
  EXPECT_EQ(r.colour_weighted[0][0], 141);
  EXPECT_EQ(r.colour_mean[0][0], 100);
  EXPECT_TRUE(r.colour_median[0][0] == 10 || r.colour_median[0][0] == 250);
  EXPECT_EQ(r.label[0], 1) << "3 square votes (3.0) beat 5 oblique ones (2.5)";
}

}  // namespace
}  // namespace hazmap
