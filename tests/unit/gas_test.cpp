// Gas mapping against answers known by construction: a lagging sensor of the
// simulator, a brute-force Kernel DM+V, a brute-force segment walk through
// walls, a plume walked past on a loop, and the files round trip.
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <random>

#include "ingest/gas.h"
#include "pipeline/gas_mapping.h"
#include "pipeline/map_render.h"
#include "pipeline/process_session.h"
#include "processing/core/voxel_key.h"
#include "processing/gas/gas_map.h"
#include "sim/sensors.h"
#include "storage/gas_grid.h"
#include "storage/point_grid.h"
#include "tests/support/test_support.h"

namespace hazmap {
namespace {

using Eigen::Vector3d;

// A concentration pulse seen through a first-order sensor with T90 = 15 s.
struct Lagged {
  std::vector<double> stamp_s, truth, reading;
};
Lagged PulseThroughSensor(double noise_ppm, uint32_t seed) {
  Lagged out;
  sim::LaggedSensor sensor(15.0, 2.0);
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  const double dt = 0.01;
  for (int k = 0; k <= 120 * 100; ++k) {
    const double t = k * dt;
    const double c = 2.0 + 100.0 * std::exp(-0.5 * std::pow((t - 60.0) / 6.0, 2));
    sensor.Step(c, dt);
    if (k % 100 == 0) {
      out.stamp_s.push_back(t);
      out.truth.push_back(c);
      out.reading.push_back(sensor.value() + noise_ppm * n(rng));
    }
  }
  return out;
}

double Rms(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += (a[i] - b[i]) * (a[i] - b[i]);
  return std::sqrt(s / double(a.size()));
}

TEST(LagTest, CompensationRecoversTheConcentrationTheSensorLagsBehind) {
  const Lagged p = PulseThroughSensor(0.5, 1);
  const gas::LagCompensated c = gas::CompensateLag(p.stamp_s, p.reading, {});
  const double raw_error = Rms(p.reading, p.truth), compensated_error = Rms(c.value, p.truth);
  EXPECT_GT(raw_error, 15.0) << "a 6 s pulse through a 15 s sensor is badly smeared";
  EXPECT_LT(compensated_error, 0.25 * raw_error);
  // The peak comes back to its time.
  const auto peak = [&](const std::vector<double>& v) {
    return p.stamp_s[size_t(std::max_element(v.begin(), v.end()) - v.begin())];
  };
  EXPECT_GE(peak(p.reading), 64.0);
  EXPECT_NEAR(peak(c.value), 60.0, 1.5);
  EXPECT_GT(c.noise_gain, 1.0) << "differentiation amplifies noise";
  EXPECT_LT(c.noise_gain, 3.0);
  for (double v : c.value) EXPECT_GE(v, 0.0);
}

TEST(LagTest, ReadingNoiseComesFromTheCleanHalfAndIgnoresSlowChanges) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.5);
  std::vector<double> v;
  for (int i = 0; i < 2000; ++i) v.push_back(5.0 + 3.0 * std::sin(i / 40.0) + n(rng));
  EXPECT_NEAR(gas::EstimateReadingNoise(v), 0.5, 0.05);
}

// Occupied voxels by brute force: sample the segment every 0.5 mm.
bool BlockedBySampling(const gas::WallGrid& walls, const Vector3d& a, const Vector3d& b) {
  const uint64_t ka = VoxelKeyOf(a, walls.voxel_m()), kb = VoxelKeyOf(b, walls.voxel_m());
  const int steps = int((b - a).norm() / 0.0005) + 1;
  for (int i = 0; i <= steps; ++i) {
    const Vector3d p = a + (b - a) * (double(i) / steps);
    const uint64_t k = VoxelKeyOf(p, walls.voxel_m());
    if (k != ka && k != kb && walls.voxels().count(k)) return true;
  }
  return false;
}

gas::WallGrid WallAtX(double x_m) {
  gas::WallGrid walls(0.1);
  std::vector<Eigen::Vector3f> pts;
  for (double y = -3; y <= 3; y += 0.02)
    for (double z = 0; z <= 3; z += 0.02) pts.emplace_back(float(x_m), float(y), float(z));
  walls.Insert(pts);
  return walls;
}

TEST(WallGridTest, SegmentsAreBlockedExactlyWhenTheyCrossAnOccupiedVoxel) {
  const gas::WallGrid walls = WallAtX(1.03);
  EXPECT_TRUE(walls.Blocked({0, 0, 1}, {2, 0.5, 1.5}));
  EXPECT_FALSE(walls.Blocked({0, 0, 1}, {0.9, 2, 2}));
  EXPECT_FALSE(walls.Blocked({1.02, 0, 1}, {0.5, 0, 1}))
      << "a reading at the wall still reaches out";
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.5, 2.5);
  int agree = 0, blocked = 0;
  for (int i = 0; i < 400; ++i) {
    const Vector3d a(u(rng), u(rng), 1 + 0.3 * u(rng)), b(u(rng), u(rng), 1 + 0.3 * u(rng));
    const bool want = BlockedBySampling(walls, a, b);
    agree += walls.Blocked(a, b) == want;
    blocked += want;
  }
  EXPECT_EQ(agree, 400);
  EXPECT_GT(blocked, 50);
}

TEST(GasKernelTest, KernelDmvMatchesTheFormulaAndWallsCutTheKernel) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Vector3d> pos;
  std::vector<double> val;
  for (int i = 0; i < 60; ++i) {
    pos.emplace_back(2.0 * u(rng), 2.0 * u(rng), 1.0 + 0.2 * u(rng));
    val.push_back(5.0 + 3.0 * u(rng));
  }
  gas::GasMapOptions o;
  Result<gas::GasKernel> k = gas::GasKernel::Build(pos, nullptr, o, {});
  ASSERT_TRUE(k.ok()) << k.status().message();
  const gas::GasMap m = k->Map("X", val, 0.5);
  ASSERT_GT(m.size(), 1000u);
  EXPECT_NEAR(
      m.background,
      0.5 * 1.645 +
          [&] {
            std::vector<double> v = val;
            std::nth_element(v.begin(), v.begin() + 3, v.end());
            return v[3];
          }(),
      1e-9);
  // Brute force at a few cells: kernel-weighted mean, confidence from the weight sum.
  const double reach = o.kernel_reach_sigmas * o.kernel_sigma_m;
  for (size_t c = 0; c < m.size(); c += 97) {
    const Vector3d x = m.Center(c);
    double w = 0, wr = 0;
    for (size_t i = 0; i < pos.size(); ++i) {
      const double d2 = (x - pos[i]).squaredNorm();
      if (d2 > reach * reach) continue;
      const double wi = std::exp(-0.5 * d2 / (o.kernel_sigma_m * o.kernel_sigma_m));
      w += wi, wr += wi * val[i];
    }
    const double alpha = 1 - std::exp(-w * w / (o.confidence_weight * o.confidence_weight));
    EXPECT_NEAR(m.confidence[c], alpha, 1e-5);
    EXPECT_NEAR(m.mean[c], alpha * wr / w + (1 - alpha) * m.background, 1e-4);
    EXPECT_GE(m.variance[c], 0.f);
  }

  // A wall at x = 0: a reading at x = -0.5 says nothing about cells behind it.
  const gas::WallGrid walls = WallAtX(0.0);
  Result<gas::GasKernel> kw = gas::GasKernel::Build({{-0.5, 0, 1}, {0.5, 0, 1}}, &walls, o, {});
  ASSERT_TRUE(kw.ok());
  const gas::GasMap mw = kw->Map("X", {100.0, 1.0}, 0.1);
  int right_side = 0;
  for (size_t c = 0; c < mw.size(); ++c) {
    const Vector3d x = mw.Center(c);
    if (x.x() > 0.15 && std::abs(x.y()) < 0.3 && std::abs(x.z() - 1) < 0.3) {
      ++right_side;
      EXPECT_LT(mw.mean[c], 1.5) << "gas does not pass the wall at " << x.transpose();
    }
  }
  EXPECT_GT(right_side, 10);
  EXPECT_FALSE(gas::GasKernel::Build({{0, 0, std::nan("")}}, nullptr, o, {}).ok());
}

// A room-sized plume walked past twice on a 6 x 3 m rectangle (at 0.4 m/s,
// 1 Hz) that does not pass over the source. (On a circle the fit would be
// degenerate: a Gaussian plume's profile along it depends only on D / L².)
struct Walked {
  std::vector<Vector3d> pos;
  std::vector<double> val;
};
Vector3d AroundTheRoom(double s_m) {
  s_m = std::fmod(s_m, 18.0);
  if (s_m < 6) return {s_m, 0, 1.2};
  if (s_m < 9) return {6, s_m - 6, 1.2};
  if (s_m < 15) return {15 - s_m, 3, 1.2};
  return {0, 18 - s_m, 1.2};
}
Walked LoopPastPlume(const Vector3d& source, double peak, uint32_t seed) {
  Walked w;
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int i = 0; i < 90; ++i) {
    const Vector3d p = AroundTheRoom(0.4 * i);
    const double c = 2.0 + peak * std::exp(-0.5 * (p - source).squaredNorm() / (1.5 * 1.5));
    w.pos.push_back(p);
    w.val.push_back(std::max(0.0, c + n(rng) * (0.5 + 0.02 * c)));
  }
  return w;
}

TEST(HotspotTest, APlumeFitFindsTheSourceOffTheWalkedPath) {
  const Vector3d source(4.0, 1.0, 1.2);  // 1 m inside the loop
  const Walked w = LoopPastPlume(source, 200.0, 5);
  Result<gas::GasKernel> k = gas::GasKernel::Build(w.pos, nullptr, {}, {});
  ASSERT_TRUE(k.ok());
  const gas::GasMap m = k->Map("CH4_ppm", w.val);
  Result<std::vector<gas::GasHotspot>> hot = gas::FindHotspots(m, w.pos, w.val, nullptr, {});
  ASSERT_TRUE(hot.ok()) << hot.status().message();
  ASSERT_EQ(hot->size(), 1u);
  const gas::GasHotspot& h = hot->front();
  EXPECT_LT((h.source_m - source).norm(), 0.3);
  EXPECT_GT((h.peak_cell_m - source).norm(), (h.source_m - source).norm())
      << "the hottest cell lies on the path, the fit beside it";
  EXPECT_LT(h.source_uncertainty_m, 0.5);
  EXPECT_NEAR(h.source_value, 202.0, 40.0);
  EXPECT_GT(h.confidence, 0.9);
  EXPECT_GT(h.readings.size(), 10u);
  EXPECT_GT(h.volume_m3, 1.0);
  EXPECT_TRUE((h.lo_m.array() <= h.peak_cell_m.array()).all());
  EXPECT_TRUE((h.hi_m.array() >= h.peak_cell_m.array()).all());

  // Clean air only: no hotspot.
  const Walked clean = LoopPastPlume(source, 0.0, 6);
  const gas::GasMap mc = k->Map("CH4_ppm", clean.val);
  Result<std::vector<gas::GasHotspot>> none =
      gas::FindHotspots(mc, clean.pos, clean.val, nullptr, {});
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->empty());
  EXPECT_NEAR(mc.background, 2.0, 0.4);
}

TEST(GasCsvTest, BadRowsAreNamedByLineAndColumn) {
  const std::map<std::string, std::string> cols = {{"CH4_ppm", "ppm"}, {"temperature_C", "degC"}};
  Result<ingest::GasLog> ok = ingest::ParseGasCsv(
      "stamp,CH4_ppm,temperature_C\n1.0,2.5,19\n2.0,3.5,19.1\n", "gas.csv", cols);
  ASSERT_TRUE(ok.ok()) << ok.status().message();
  ASSERT_NE(ok->Find("CH4"), nullptr);
  EXPECT_EQ(ok->Find("CH4")->value, (std::vector<double>{2.5, 3.5}));
  EXPECT_EQ(ok->Find("temperature_C"), nullptr) << "not a concentration";
  const auto error = [&](const std::string& text) {
    Result<ingest::GasLog> r = ingest::ParseGasCsv(text, "gas.csv", cols);
    return r.ok() ? std::string("ok") : r.status().message();
  };
  EXPECT_NE(error("stamp,CH4_ppm\n1,2\n").find("temperature_C"), std::string::npos);
  EXPECT_NE(error("stamp,CH4_ppm,temperature_C,H2S_ppm\n").find("H2S_ppm"), std::string::npos);
  EXPECT_NE(error("stamp,CH4_ppm,temperature_C\n2,1,1\n1,1,1\n").find("line 3"), std::string::npos);
  const std::string nan = error("stamp,CH4_ppm,temperature_C\n1,nan,1\n");
  EXPECT_NE(nan.find("line 2, column \"CH4_ppm\""), std::string::npos) << nan;
  EXPECT_NE(error("stamp,CH4_ppm,temperature_C\n1,2\n").find("line 2"), std::string::npos);
  EXPECT_NE(error("time,CH4_ppm,temperature_C\n").find("stamp"), std::string::npos);
  EXPECT_FALSE(ingest::ParseGasCalibration(R"({"gas":{"t90_s":-3}})", "c").ok());
  EXPECT_FALSE(ingest::ParseGasCalibration(R"({"gas":{"inlet_position_m":[0,1]}})", "c").ok());
  EXPECT_FALSE(ingest::ParseGasCalibration(R"({"gas":{"t90_s":1e999}})", "c").ok()) << "overflow";
  Result<ingest::GasCalibration> calib =
      ingest::ParseGasCalibration(R"({"gas":{"t90_s":12,"inlet_position_m":[0,0.1,-0.2]}})", "c");
  ASSERT_TRUE(calib.ok());
  EXPECT_EQ(calib->t90_s, 12.0);
  EXPECT_EQ(calib->inlet_lidar_m, Vector3d(0, 0.1, -0.2));
}

TEST(GasFilesTest, TheLayerRoundTripsThroughGasVdbAndGasJson) {
  test::TempDir dir;
  ingest::GasSession session;
  session.calibration.t90_s = 15.0;
  session.calibration.inlet_lidar_m = {0, 0, -0.2};
  const Vector3d source(4.0, 1.0, 1.4);
  const Walked w = LoopPastPlume(source, 150.0, 9);
  std::vector<StampedPose> traj;
  session.log.columns.push_back({"CH4_ppm", "ppm", true, {}});
  session.log.columns.push_back({"temperature_C", "degC", false, {}});
  sim::LaggedSensor sensor(15.0, w.val[0]);  // what the rig's sensor reports
  for (size_t i = 0; i < w.pos.size(); ++i) {
    for (int k = 0; k < 100; ++k) sensor.Step(w.val[i], 0.01);
    StampedPose p;
    p.stamp_s = double(i);
    p.T_world_lidar.translation() = w.pos[i] + Vector3d(0, 0, 0.2);
    traj.push_back(p);
    session.log.stamp_s.push_back(double(i));
    session.log.columns[0].value.push_back(sensor.value());
    session.log.columns[1].value.push_back(19.0);
  }
  PointCloud walls;  // a wall beyond the loop
  for (double y = -3; y <= 6; y += 0.03)
    for (double z = 0; z <= 3; z += 0.03) walls.xyz_m.emplace_back(6.6f, float(y), float(z));
  Result<pipeline::GasLayer> layer = pipeline::MapGas(session, traj, &walls, {}, {});
  ASSERT_TRUE(layer.ok()) << layer.status().message();
  ASSERT_EQ(layer->species.size(), 1u) << "temperature is not mapped";
  EXPECT_EQ(layer->inlet_world_m[3], w.pos[3]);
  ASSERT_EQ(layer->species[0].hotspots.size(), 1u);
  EXPECT_LT((layer->species[0].hotspots[0].source_m - source).norm(), 0.8);
  ASSERT_TRUE(pipeline::WriteGasLayer(dir.path(), *layer).ok());

  Result<std::optional<pipeline::GasLayer>> back = pipeline::ReadGasLayer(dir.path());
  ASSERT_TRUE(back.ok()) << back.status().message();
  ASSERT_TRUE(back->has_value());
  const pipeline::GasLayer& b = **back;
  ASSERT_NE(b.Find("CH4"), nullptr);
  const gas::GasMap &m0 = layer->species[0].map, &m1 = b.Find("CH4")->map;
  ASSERT_EQ(m0.size(), m1.size());
  EXPECT_EQ(m0.cells, m1.cells);
  EXPECT_EQ(m0.mean, m1.mean);
  EXPECT_EQ(m0.variance, m1.variance);
  EXPECT_EQ(m0.confidence, m1.confidence);
  EXPECT_DOUBLE_EQ(m0.background, m1.background);
  EXPECT_EQ(b.walls.voxels(), layer->walls.voxels());
  EXPECT_EQ(b.Find("CH4")->hotspots[0].readings, layer->species[0].hotspots[0].readings);
  EXPECT_EQ(b.Find("CH4")->value, layer->species[0].value);
  EXPECT_EQ(b.t90_s, 15.0);

  Result<std::optional<pipeline::GasLayer>> none = pipeline::ReadGasLayer(dir.path() / "nothing");
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());

  // Without its points the directory holds no map, gas layer or not.
  Result<pipeline::RenderResult> no_map =
      pipeline::RenderMap(dir.path(), dir.path() / "gas.png", {});
  EXPECT_EQ(no_map.status().code(), StatusCode::kNotFound);
  EXPECT_NE(no_map.status().message().find("hazmap process"), std::string::npos);

  // The picture: the heat map over the structure, hottest near the source.
  ASSERT_TRUE(storage::WritePointGrid(dir.path() / pipeline::kPointsGrid, walls, {}).ok());
  pipeline::RenderOptions ro;
  ro.pixels_per_m = 50;
  Result<pipeline::RenderResult> r = pipeline::RenderMap(dir.path(), dir.path() / "gas.png", ro);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->species, "CH4_ppm");
  EXPECT_EQ(r->hotspots, 1);
  EXPECT_EQ(r->points_drawn, walls.size());
  EXPECT_NEAR(r->value_hi, layer->species[0].hotspots[0].peak_value, 1e-3);
  const cv::Mat png = cv::imread((dir.path() / "gas.png").string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(png.empty());
  EXPECT_EQ(png.cols, r->width_px);
  EXPECT_EQ(png.rows, r->height_px);
  const auto colourful = [](const cv::Vec3b& p) {
    return std::max({p[0], p[1], p[2]}) - std::min({p[0], p[1], p[2]}) > 60;
  };
  // The map area starts 12 px from the left and 34 px from the top, at x = -0.25 m.
  const auto pixel = [&](double x, double y) {
    return png.at<cv::Vec3b>(int(34 + (r->pixels_per_m * (6.25 - y))),
                             int(12 + r->pixels_per_m * (x + 0.25)));
  };
  EXPECT_TRUE(colourful(pixel(4.0, 0.0))) << "gas on the walk near the source";
  EXPECT_FALSE(colourful(pixel(0.0, 3.0))) << "clean air far from it";
  EXPECT_FALSE(pipeline::RenderMap(dir.path(), dir.path() / "x.png",
                                   [] {
                                     pipeline::RenderOptions bad;
                                     bad.layer = "labels";
                                     return bad;
                                   }())
                   .ok());
  pipeline::RenderOptions upside_down;  // --slab 3 1
  upside_down.slab_lo_m = 3, upside_down.slab_hi_m = 1;
  Result<pipeline::RenderResult> flipped =
      pipeline::RenderMap(dir.path(), dir.path() / "x.png", upside_down);
  EXPECT_EQ(flipped.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(flipped.status().message().find("slab's low end must be below"), std::string::npos);
}

}  // namespace
}  // namespace hazmap
