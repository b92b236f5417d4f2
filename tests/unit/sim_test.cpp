// The simulator checked by independent means: brute-force ray casting, exact
// surface distances, the lag model's T90, determinism, walk clearance.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "ingest/pcd.h"
#include "ingest/session.h"
#include "sim/gas.h"
#include "sim/rng.h"
#include "sim/sensors.h"
#include "sim/ship.h"
#include "sim/simulate.h"
#include "sim/truth.h"
#include "tests/support/test_support.h"

namespace hazmap::sim {
namespace {

using Eigen::Vector3d;

const ShipLayout& SmallShip() {
  static const ShipLayout layout = [] {
    ShipOptions o;  // the `small` preset's ship
    return GenerateShip(o, 7);
  }();
  return layout;
}

const Walk& SmallWalk() {
  static const Walk walk = [] {
    WalkOptions o;
    o.duration_s = 120;
    return Walk::Plan(SmallShip().tour, o, 7);
  }();
  return walk;
}

TEST(SceneTest, HasTheShipInteriorTheIssueAsksFor) {
  const Scene& s = SmallShip().scene;
  std::set<uint16_t> classes;
  for (const Primitive& p : s.primitives) classes.insert(p.class_id);
  EXPECT_EQ(classes.size(), size_t(kClassCount - 1)) << "every surface class appears";
  std::set<std::string> kinds, openings;
  std::set<int> decks;
  for (const Compartment& c : s.compartments) kinds.insert(c.kind), decks.insert(c.deck);
  for (const Opening& o : s.openings) openings.insert(o.kind);
  for (const char* k : {"engine_room", "cargo_hold", "cabin", "corridor", "ballast_tank"})
    EXPECT_TRUE(kinds.count(k)) << k;
  for (const char* k : {"door", "manhole", "stair"}) EXPECT_TRUE(openings.count(k)) << k;
  EXPECT_GE(decks.size(), 2u);
  for (const Opening& o : s.openings) {
    if (o.kind == "door") {
      EXPECT_NEAR(o.width_m, 0.8, 1e-9);
      EXPECT_NEAR(o.height_m, 1.9, 1e-9);
    }
    if (o.kind == "manhole") {
      EXPECT_NEAR(o.width_m, 0.6, 1e-9);
    }
  }
}

TEST(SceneTest, BvhRaycastEqualsBruteForce) {
  const Scene& s = SmallShip().scene;
  Rng rng(11);
  const Vector3d lo = s.bounds_lo(), hi = s.bounds_hi();
  int hits = 0;
  for (int i = 0; i < 20000; ++i) {
    const Vector3d o(rng.Uniform(lo.x(), hi.x()), rng.Uniform(lo.y(), hi.y()),
                     rng.Uniform(lo.z(), hi.z()));
    const Vector3d d = Vector3d(rng.Normal(), rng.Normal(), rng.Normal()).normalized();
    const auto a = s.Raycast(o, d, 0.0, 50.0), b = s.RaycastBruteForce(o, d, 0.0, 50.0);
    ASSERT_EQ(a.has_value(), b.has_value()) << "ray " << i;
    if (!a) continue;
    ++hits;
    EXPECT_NEAR(a->range_m, b->range_m, 1e-9) << "ray " << i;
    // The hit point lies on the surface of the primitive it names.
    EXPECT_NEAR(SurfaceDistance(s.primitives[a->primitive], o + d * a->range_m), 0.0, 1e-6);
  }
  EXPECT_GT(hits, 15000);
}

TEST(SceneTest, NearestSurfaceEqualsBruteForce) {
  const Scene& s = SmallShip().scene;
  Rng rng(12);
  const Vector3d lo = s.bounds_lo(), hi = s.bounds_hi();
  for (int i = 0; i < 3000; ++i) {
    const Vector3d p(rng.Uniform(lo.x(), hi.x()), rng.Uniform(lo.y(), hi.y()),
                     rng.Uniform(lo.z(), hi.z()));
    double brute = 1e9;
    for (const Primitive& prim : s.primitives) brute = std::min(brute, SurfaceDistance(prim, p));
    const auto n = s.NearestSurface(p, 5.0);
    if (brute > 5.0) {
      EXPECT_FALSE(n.has_value());
      continue;
    }
    ASSERT_TRUE(n.has_value());
    EXPECT_NEAR(n->distance_m, brute, 1e-9);
  }
}

TEST(SceneTest, CylinderDistanceAndIntersectionByHand) {
  Primitive c;
  c.shape = Primitive::Shape::kCylinder;
  c.axis = 2;
  c.lo_m = {-1, -1, 0};
  c.hi_m = {1, 1, 2};  // radius 1, z 0..2
  EXPECT_NEAR(SurfaceDistance(c, {3, 0, 1}), 2.0, 1e-12);
  EXPECT_NEAR(SurfaceDistance(c, {0, 0, 1}), 1.0, 1e-12);    // centre: nearest is the side
  EXPECT_NEAR(SurfaceDistance(c, {0, 0, 1.9}), 0.1, 1e-12);  // near the top cap
  EXPECT_NEAR(SurfaceDistance(c, {4, 0, 6}), 5.0, 1e-12);    // 3 out radially, 4 above
  auto h = IntersectPrimitive(c, {5, 0, 1}, {-1, 0, 0}, 0, 100);
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->range_m, 4.0, 1e-12);
  EXPECT_NEAR(h->normal.x(), 1.0, 1e-12);
  h = IntersectPrimitive(c, {0.5, 0, 10}, {0, 0, -1}, 0, 100);
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->range_m, 8.0, 1e-12);
  EXPECT_NEAR(h->normal.z(), 1.0, 1e-12);
}

// The whole tour of every preset's ship, for a few seeds: the rig never
// touches structure, passes through many compartments, at 0.3-0.6 m/s.
TEST(WalkTest, KeepsClearOfStructureAndWalksAtHandCarriedSpeed) {
  for (const char* preset : {"tiny", "small", "ship"}) {
    for (uint64_t seed : {1, 2, 3}) {
      Result<SimulateOptions> o = PresetOptions(preset);
      ASSERT_TRUE(o.ok());
      const ShipLayout layout = GenerateShip(o->ship, seed);
      const Scene& s = layout.scene;
      double tour_m = 0;
      for (size_t i = 1; i < layout.tour.size(); ++i)
        tour_m += (layout.tour[i].floor_m - layout.tour[i - 1].floor_m).norm();
      WalkOptions wo;
      wo.duration_s = tour_m / 0.45;  // about the whole tour once
      const Walk w = Walk::Plan(layout.tour, wo, seed);
      double min_clearance = 1e9;
      std::set<int> rooms;
      for (double t = w.start_s(); t <= w.end_s(); t += 0.05) {
        const Vector3d p = w.PoseAt(t).translation();
        const auto n = s.NearestSurface(p, 2.0);
        if (n && n->distance_m < 0.1) {
          const int c = s.CompartmentAt(p);
          ADD_FAILURE() << preset << " seed " << seed << " t=" << t - w.start_s() << " at "
                        << p.transpose() << " touches "
                        << Classes()[s.primitives[n->primitive].class_id - 1].name << " in "
                        << (c >= 0 ? s.compartments[c].name : "-");
          break;
        }
        if (n) min_clearance = std::min(min_clearance, n->distance_m);
        if (int c = s.CompartmentAt(p); c >= 0) rooms.insert(c);
      }
      EXPECT_GE(rooms.size(), s.compartments.size() * 3 / 4) << preset << " seed " << seed;
      for (double t = w.start_s(); t + 1.0 <= w.end_s(); t += 1.0) {
        const double v =
            (w.PoseAt(t + 1).translation() - w.PoseAt(t).translation()).head<2>().norm();
        EXPECT_LT(v, 0.65) << preset << " seed " << seed << " at t=" << t - w.start_s();
      }
      const double mean_v = w.length_m() / (w.end_s() - w.start_s());
      EXPECT_GT(mean_v, 0.3);
      EXPECT_LT(mean_v, 0.6);
    }
  }
}

TEST(LidarTest, PointsLieOnTheirSurfacesWithinTheNoiseModel) {
  const Scene& s = SmallShip().scene;
  const Walk& w = SmallWalk();
  LidarModel m;
  std::vector<double> clean, flagged_outlier;
  uint64_t total = 0;
  for (uint64_t k = 0; k < 40; k += 4) {
    const double stamp = w.start_s() + 1.0 + 0.1 * k;
    const LidarFrame f = ScanFrame(s, w, m, k, stamp, 3);
    total += f.cloud.size();
    std::vector<char> kind(f.cloud.size(), 0);
    for (uint32_t i : f.outlier) kind[i] = 'o';
    for (uint32_t i : f.mixed) kind[i] = 'm';
    for (size_t i = 0; i < f.cloud.size(); ++i) {
      // The pose at the point's own time (the sensor pose is held per millisecond).
      const double t = stamp + std::floor(f.cloud.t_s[i] / 0.001 + 1e-9) * 0.001;
      const Vector3d p = w.PoseAt(t) * f.cloud.xyz_m[i].cast<double>();
      const auto n = s.NearestSurface(p, 10.0);
      const double d = n ? n->distance_m : 10.0;
      if (kind[i] == 0) clean.push_back(d);
      if (kind[i] == 'o') flagged_outlier.push_back(d);
    }
    EXPECT_GT(f.cloud.size(), 19000u) << "closed interior: nearly every ray returns";
  }
  double ss = 0;
  size_t beyond = 0;
  for (double d : clean) ss += d * d, beyond += d > 4 * m.range_noise_m;
  const double rms = std::sqrt(ss / clean.size());
  // Range noise projects onto the surface normal, so the RMS distance is at most sigma.
  EXPECT_LT(rms, 1.05 * m.range_noise_m);
  EXPECT_GT(rms, 0.3 * m.range_noise_m);
  EXPECT_LT(double(beyond) / clean.size(), 1e-3);
  // Spurious returns are marked, at about the configured share, and mostly off-surface.
  EXPECT_NEAR(double(flagged_outlier.size()) / total, m.outlier_share, 0.001);
  const size_t off = std::count_if(flagged_outlier.begin(), flagged_outlier.end(),
                                   [&](double d) { return d > 4 * m.range_noise_m; });
  EXPECT_GT(double(off) / flagged_outlier.size(), 0.6);
}

TEST(LidarTest, VisibilityTruthAgreesWithBruteForceRayCast) {
  const Scene& s = SmallShip().scene;
  const Walk& w = SmallWalk();
  LidarModel m;
  Rng rng(5);
  int visible = 0, checked = 0;
  for (int pose = 0; pose < 20; ++pose) {
    const Eigen::Isometry3d T = w.PoseAt(w.start_s() + 5.0 * pose);
    const Vector3d o = T.translation();
    for (int i = 0; i < 500; ++i) {
      // Points on surfaces: hits of random rays from random places near the walk.
      const Vector3d from =
          o + Vector3d(rng.Uniform(-3, 3), rng.Uniform(-3, 3), rng.Uniform(-1, 1));
      const Vector3d d = Vector3d(rng.Normal(), rng.Normal(), rng.Normal()).normalized();
      const auto h = s.RaycastBruteForce(from, d, 0.0, 30.0);
      if (!h) continue;
      const Vector3d p = from + d * h->range_m;
      // Brute force: the elevation in the sensor frame, the range, and every primitive.
      const Vector3d ray = p - o;
      const Vector3d dir_s = T.linear().transpose() * ray.normalized();
      const double el_deg = std::asin(std::clamp(dir_s.z(), -1.0, 1.0)) * 180.0 / M_PI;
      bool expect = ray.norm() >= m.min_range_m && ray.norm() <= m.max_range_m &&
                    el_deg >= m.elevation_min_deg && el_deg <= m.elevation_max_deg;
      if (expect) {
        const auto block = s.RaycastBruteForce(o, ray.normalized(), 0.0, ray.norm() - 0.05);
        expect = !block.has_value();
      }
      EXPECT_EQ(IsVisible(s, m, T, p, 0.05), expect) << "pose " << pose << " point " << i;
      visible += expect;
      ++checked;
    }
  }
  EXPECT_GT(visible, checked / 20) << "the check covers visible points too";
  EXPECT_LT(visible, checked) << "and hidden ones";
}

TEST(GasTest, FirstOrderLagReproducesT90) {
  for (double t90 : {5.0, 15.0, 20.0}) {
    LaggedSensor sensor(t90, 0.0);
    const double dt = 0.005;
    double t = 0;
    while (sensor.value() < 0.9) t += dt, sensor.Step(1.0, dt);
    EXPECT_NEAR(t, t90, 2 * dt) << "T90 " << t90;
  }
}

TEST(GasTest, PlumeStaysInsideItsCompartmentAndLeaksThroughOpenings) {
  const Scene& s = SmallShip().scene;
  GasField field = PlaceGasSources(s, SmallWalk(), 1, 4);
  ASSERT_EQ(field.sources.size(), 1u);
  const GasSource& src = field.sources[0];
  const double bg = src.species == "CH4" ? 1.9 : 0.5;
  field.fluctuation = 0;
  EXPECT_NEAR(field.Concentration(s, src.species, src.position_m, 0), bg + src.peak_ppm, 1e-9);
  for (size_t c = 0; c < s.compartments.size(); ++c) {
    if (int(c) == src.compartment) continue;
    bool neighbour = false;
    for (const Opening& o : s.openings)
      neighbour |= (o.from == src.compartment && o.to == int(c)) ||
                   (o.to == src.compartment && o.from == int(c));
    const Vector3d centre = 0.5 * (s.compartments[c].lo_m + s.compartments[c].hi_m);
    const double v = field.Concentration(s, src.species, centre, 0);
    if (neighbour) {
      EXPECT_LE(v, bg + field.leak_factor * src.peak_ppm + 1e-9);
    } else {
      EXPECT_DOUBLE_EQ(v, bg) << s.compartments[c].name << " is sealed off";
    }
  }
}

TEST(SimulateTest, SameSeedGivesByteIdenticalSessionsWhateverTheThreadCount) {
  test::TempDir dir;
  Result<SimulateOptions> o = PresetOptions("tiny");
  ASSERT_TRUE(o.ok());
  o->frames = 12;
  o->seed = 21;
  o->threads = 1;
  ASSERT_TRUE(Simulate(*o, dir.path() / "a").ok());
  o->threads = 2;
  ASSERT_TRUE(Simulate(*o, dir.path() / "b").ok());
  o->seed = 22;
  ASSERT_TRUE(Simulate(*o, dir.path() / "c").ok());
  // session.json holds every session file's sha256.
  EXPECT_EQ(test::ReadFile(dir.path() / "a/session.json"),
            test::ReadFile(dir.path() / "b/session.json"));
  EXPECT_NE(test::ReadFile(dir.path() / "a/session.json"),
            test::ReadFile(dir.path() / "c/session.json"));
  for (const char* f : {"scene.json", "trajectory.txt", "point_flags.csv", "observed_surface.pcd",
                        "gas.json", "labels/000001.png"})
    EXPECT_EQ(test::ReadFile(dir.path() / "a/truth" / f),
              test::ReadFile(dir.path() / "b/truth" / f))
        << f;

  // A valid format-v1 session; truth/ is beside it, not in it.
  Result<ingest::SessionInfo> info = ingest::ValidateSessionDir(dir.path() / "a");
  ASSERT_TRUE(info.ok()) << info.status().message();
  EXPECT_EQ(info->frame_paths.size(), 12u);
  for (const auto& [path, sha] : info->manifest.files) EXPECT_NE(path.rfind("truth/", 0), 0u);
  EXPECT_TRUE(info->manifest.files.count("imu.csv"));
  EXPECT_TRUE(info->manifest.files.count("gas.csv"));
  EXPECT_TRUE(info->manifest.files.count("labels/000000.png"));
  EXPECT_EQ(info->manifest.gas_columns.at("CH4_ppm"), "ppm");

  // The written trajectory drifts from the truth, by centimetres.
  Result<Truth> truth = LoadTruth(dir.path() / "a");
  ASSERT_TRUE(truth.ok()) << truth.status().message();
  ASSERT_EQ(truth->trajectory.size(), info->trajectory.size());
  double max_err = 0;
  for (size_t k = 0; k < info->trajectory.size(); ++k)
    max_err = std::max(max_err, (info->trajectory[k].T_world_lidar.translation() -
                                 truth->trajectory[k].T_world_lidar.translation())
                                    .norm());
  EXPECT_GT(max_err, 0.002);
  EXPECT_LT(max_err, 0.1);
  EXPECT_FALSE(truth->flags.empty());
  EXPECT_GT(truth->observed_surface_m.size(), 10000u);
  EXPECT_TRUE(truth->has_gas);
}

}  // namespace
}  // namespace hazmap::sim
