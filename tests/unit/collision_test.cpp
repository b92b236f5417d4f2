// Distances to the map's structure against brute force, breaches and early
// warnings on trajectories with known contact times, and frame chains.
#include <gtest/gtest.h>

#include <random>

#include "processing/planning/collision.h"

namespace hazmap {
namespace {

TEST(Collision, DistanceMatchesBruteForceWithinAVoxel) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-3, 3);
  PointCloud c;
  for (int i = 0; i < 3000; ++i) c.xyz_m.emplace_back(u(rng), u(rng), 0.2f * u(rng));
  planning::StructureDistanceOptions every;  // a sparse cloud: every point is structure
  every.min_points_per_voxel = 1;
  every.min_share_of_densest_neighbour = 0;
  const planning::StructureDistance field(c, every);
  const double diag = std::sqrt(3.0) * 0.05;
  std::uniform_real_distribution<double> q(-5, 5);
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector3d p(q(rng), q(rng), q(rng));
    double best = INFINITY;
    for (const Eigen::Vector3f& x : c.xyz_m) best = std::min(best, (x.cast<double>() - p).norm());
    const double d = field.Distance(p);
    if (best >= every.max_distance_m) continue;
    // The nearest centroid and the nearest point share a voxel or are nearer.
    EXPECT_NEAR(d, best, diag) << "at " << p.transpose();
  }
}

// A dense wall at x = 0 with a thinner layer of noise 5-10 cm in front of
// it, and an isolated sparse strut far away: the layer is not structure, the
// strut is.
TEST(Collision, NoiseBesideADenseSurfaceIsNotStructureButASparseStrutIs) {
  PointCloud c;
  for (float y = 0.0025f; y < 1; y += 0.005f)
    for (float z = 0.0025f; z < 1; z += 0.005f) c.xyz_m.emplace_back(0.01f, y, z);  // 100 / voxel
  for (float y = 0.005f; y < 1; y += 0.0125f)
    for (float z = 0.005f; z < 1; z += 0.0125f) c.xyz_m.emplace_back(0.07f, y, z);    // 16 / voxel
  for (float z = 0.005f; z < 1; z += 0.0125f) c.xyz_m.emplace_back(2.02f, 0.52f, z);  // 4 / voxel
  for (float z = 0.005f; z < 1; z += 0.0125f) c.xyz_m.emplace_back(2.03f, 0.53f, z);
  planning::StructureDistanceOptions o;
  o.min_points_per_voxel = 6;
  const planning::StructureDistance field(c, o);
  EXPECT_NEAR(field.Distance({0.5, 0.5, 0.5}), 0.49, 0.03) << "the wall, not the layer at 0.07";
  EXPECT_NEAR(field.Distance({2.5, 0.525, 0.5}), 0.475, 0.03) << "the strut is kept";
  o.min_share_of_densest_neighbour = 0;
  EXPECT_NEAR(planning::StructureDistance(c, o).Distance({0.5, 0.5, 0.5}), 0.43, 0.03)
      << "without the rule the layer counts";
}

// A wall at x = 5 (points every 2 cm); a sphere of 0.3 m moving along +x at 1 m/s.
TEST(Collision, WarningsComeAHorizonBeforeTheBreachAndContactIsFound) {
  PointCloud wall;
  for (float y = -2; y <= 2; y += 0.02f)
    for (float z = -2; z <= 2; z += 0.02f) wall.xyz_m.emplace_back(5.0f, y, z);
  const planning::StructureDistance field(wall, {});
  std::vector<planning::PoseSample> path;
  for (double t = 0; t <= 6; t += 0.1) {
    planning::PoseSample s;
    s.t_s = t;
    s.T_world_machine.translation() = Eigen::Vector3d(t, 0.01, 0.01);
    path.push_back(s);
  }
  planning::Envelope sphere;
  sphere.radius_m = 0.3;
  planning::CollisionOptions o;
  o.safe_distance_m = 0.5;
  o.horizon_s = 3.0;
  Result<planning::TrajectoryCheck> r = planning::CheckTrajectory(field, sphere, path, o);
  ASSERT_TRUE(r.ok()) << r.status().message();
  ASSERT_EQ(r->warnings.size(), 1u);
  const planning::CollisionWarning& w = r->warnings[0];
  // The surface is voxelised: breach and contact within a voxel's travel (0.1 s).
  EXPECT_NEAR(w.breach_s, 4.2, 0.11);
  EXPECT_NEAR(w.lead_s, 3.0, 0.11);
  EXPECT_NEAR(w.contact_s, 4.7, 0.11);
  EXPECT_FALSE(r->clear);
  // Stopping at 3.5 m: clear all the way.
  path.resize(36);
  r = planning::CheckTrajectory(field, sphere, path, o);
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->clear);
  EXPECT_NEAR(r->min_clearance_m, 5.0 - 3.5 - 0.3, 0.05);
  // A capsule pointing at the wall reaches it earlier by its length.
  planning::Envelope capsule;
  capsule.shape = planning::Envelope::Shape::kCapsule;
  capsule.radius_m = 0.3;
  capsule.length_m = 0.5;
  r = planning::CheckTrajectory(field, capsule, path, o);
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->min_clearance_m, 5.0 - 4.0 - 0.3, 0.05);
  // Bad input is named.
  std::vector<planning::PoseSample> back = {path[3], path[2]};
  EXPECT_NE(planning::CheckTrajectory(field, sphere, back, o).status().message().find("sample 1"),
            std::string::npos);
  planning::Envelope flat;
  flat.shape = planning::Envelope::Shape::kBox;
  EXPECT_EQ(planning::CheckTrajectory(field, flat, path, o).status().code(),
            StatusCode::kInvalidArgument);
}

TEST(Collision, FrameChainsComposeJointsOverTime) {
  // Base at (1, 0, 0); a joint turning about z at 90 deg/s; a tool 0.5 m out.
  planning::FrameLink base{"base", {{0.0, Eigen::Isometry3d(Eigen::Translation3d(1, 0, 0))}}};
  planning::FrameLink joint{
      "joint",
      {{0.0, Eigen::Isometry3d::Identity()},
       {1.0, Eigen::Isometry3d(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()))}}};
  planning::FrameLink tool{"tool", {{0.0, Eigen::Isometry3d(Eigen::Translation3d(0.5, 0, 0))}}};
  const std::vector<planning::FrameLink> chain = {base, joint, tool};
  const std::vector<double> times = {0.0, 0.5, 1.0};
  Result<std::vector<planning::PoseSample>> poses = planning::ComposeFrameChain(chain, times);
  ASSERT_TRUE(poses.ok()) << poses.status().message();
  EXPECT_TRUE((*poses)[0].T_world_machine.translation().isApprox(Eigen::Vector3d(1.5, 0, 0), 1e-9));
  const double h = 0.5 * std::sqrt(0.5);
  EXPECT_TRUE(
      (*poses)[1].T_world_machine.translation().isApprox(Eigen::Vector3d(1 + h, h, 0), 1e-9));
  EXPECT_TRUE((*poses)[2].T_world_machine.translation().isApprox(Eigen::Vector3d(1, 0.5, 0), 1e-9));
  planning::FrameLink empty{"arm", {}};
  const std::vector<planning::FrameLink> broken = {base, empty};
  EXPECT_NE(planning::ComposeFrameChain(broken, times).status().message().find("'arm'"),
            std::string::npos);
}

}  // namespace
}  // namespace hazmap
