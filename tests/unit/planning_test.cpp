// Deck slices, skeleton, compartments and paths on a synthetic deck whose
// walls are known exactly: three rooms in a row joined by a 0.8 m door and
// a 0.6 m manhole (sill 0.45 m, top 1.25 m).
#include <gtest/gtest.h>

#include <cmath>
#include <tuple>

#include "processing/planning/compartments.h"
#include "processing/planning/deck_slice.h"
#include "processing/planning/path_planner.h"
#include "processing/planning/skeleton.h"

namespace hazmap {
namespace {

struct Segment {
  Eigen::Vector2d a, b;
};

// The walls as they cross the slice (0.6-1.2 m): the door and the manhole are open there.
std::vector<Segment> SliceWalls() {
  return {{{0, 0}, {13, 0}},  {{13, 0}, {13, 4}}, {{13, 4}, {0, 4}},    {{0, 4}, {0, 0}},
          {{5, 0}, {5, 1.6}}, {{5, 2.4}, {5, 4}}, {{10, 0}, {10, 1.7}}, {{10, 2.3}, {10, 4}}};
}

double DistanceToWalls(const Eigen::Vector2d& p) {
  double best = INFINITY;
  for (const Segment& s : SliceWalls()) {
    const Eigen::Vector2d d = s.b - s.a;
    const double t = std::clamp((p - s.a).dot(d) / d.squaredNorm(), 0.0, 1.0);
    best = std::min(best, (s.a + t * d - p).norm());
  }
  return best;
}

// Walls sampled every 3 cm up to the deckhead, the door's lintel and the
// manhole's sill and top; the deckhead every 5 cm.
PointCloud Deck() {
  PointCloud c;
  auto wall = [&](Eigen::Vector2d a, Eigen::Vector2d b, double z0, double z1) {
    const int n = int(std::ceil((b - a).norm() / 0.03));
    for (int i = 0; i <= n; ++i)
      for (double z = z0; z <= z1; z += 0.03) {
        const Eigen::Vector2d p = a + (b - a) * (double(i) / n);
        c.xyz_m.emplace_back(float(p.x()), float(p.y()), float(z));
      }
  };
  for (const Segment& s : SliceWalls()) wall(s.a, s.b, 0, 2.95);
  wall({5, 1.6}, {5, 2.4}, 1.9, 2.95);     // over the door
  wall({10, 1.7}, {10, 2.3}, 0, 0.45);     // the manhole's sill
  wall({10, 1.7}, {10, 2.3}, 1.25, 2.95);  // and above it
  for (double x = 0; x <= 13; x += 0.05)
    for (double y = 0; y <= 4; y += 0.05) c.xyz_m.emplace_back(float(x), float(y), 2.95f);
  return c;
}

std::vector<Eigen::Vector2d> Walk() {
  std::vector<Eigen::Vector2d> w;
  for (double x = 1; x <= 12; x += 0.1) w.emplace_back(x, 2.0);
  return w;
}

TEST(Planning, SliceSkeletonAndCompartmentsOfThreeRooms) {
  Result<planning::DeckGrid> grid = planning::SliceDeck(Deck(), Walk(), {});
  ASSERT_TRUE(grid.ok()) << grid.status().message();
  EXPECT_EQ(grid->StateAt({2.5, 1.0}), planning::DeckGrid::kFree);
  EXPECT_EQ(grid->StateAt({5.0, 1.0}), planning::DeckGrid::kOccupied);
  EXPECT_EQ(grid->StateAt({-1.0, 1.0}), planning::DeckGrid::kUnknown);

  Result<planning::Skeleton> skeleton = planning::BuildSkeleton(*grid, {}, {});
  ASSERT_TRUE(skeleton.ok()) << skeleton.status().message();
  ASSERT_GT(skeleton->nodes.size(), 20u);
  // Clearances never overstate the distance to the walls, and are close to it.
  for (const planning::SkeletonNode& n : skeleton->nodes) {
    const double truth = DistanceToWalls(n.xy_m);
    EXPECT_LE(n.clearance_m, truth + 1e-9);
    EXPECT_GE(n.clearance_m, truth - 2 * grid->cell_m);
  }

  const planning::DeckCompartments rooms = planning::FindCompartments(*grid, *skeleton, {});
  ASSERT_EQ(rooms.compartments.size(), 3u);
  ASSERT_EQ(rooms.openings.size(), 2u);
  std::vector<planning::DeckOpening> openings = rooms.openings;
  std::sort(openings.begin(), openings.end(),
            [](const planning::DeckOpening& a, const planning::DeckOpening& b) {
              return a.xy_m.x() < b.xy_m.x();
            });
  EXPECT_NEAR(openings[0].xy_m.x(), 5.0, 0.1);
  EXPECT_NEAR(openings[0].xy_m.y(), 2.0, 0.15);
  EXPECT_NEAR(openings[0].width_m, 0.8, 0.11);  // within two cells
  EXPECT_NEAR(openings[1].xy_m.x(), 10.0, 0.1);
  EXPECT_NEAR(openings[1].width_m, 0.6, 0.11);
  double area = 0;
  for (const planning::DeckCompartment& c : rooms.compartments) area += c.area_m2;
  EXPECT_NEAR(area, 13 * 4, 2.5);
}

TEST(Planning, ClearanceMapIsTheExactTransformLessHalfACellDiagonal) {
  Result<planning::DeckGrid> grid = planning::SliceDeck(Deck(), Walk(), {});
  ASSERT_TRUE(grid.ok());
  const planning::ClearanceMap map = planning::ComputeClearance(*grid);
  std::vector<Eigen::Vector2i> blocked;
  for (int y = 0; y < grid->height; ++y)
    for (int x = 0; x < grid->width; ++x)
      if (grid->at(x, y) != planning::DeckGrid::kFree) blocked.emplace_back(x, y);
  for (int y = 3; y < grid->height; y += 7)
    for (int x = 3; x < grid->width; x += 11) {
      if (grid->at(x, y) != planning::DeckGrid::kFree) continue;
      double best = INFINITY;
      for (const Eigen::Vector2i& b : blocked)
        best = std::min(best, (b - Eigen::Vector2i(x, y)).cast<double>().norm());
      const double expected = best * grid->cell_m - 0.5 * std::sqrt(2.0) * grid->cell_m;
      EXPECT_NEAR(map.clearance_m[size_t(y) * size_t(grid->width) + size_t(x)], expected, 1e-4);
      EXPECT_NEAR(map.At(grid->Center(x, y)), expected, 1e-4);
    }
}

TEST(Planning, PathsKeepTheirClearanceAndNarrowOpeningsStopWideMachines) {
  Result<planning::DeckGrid> grid = planning::SliceDeck(Deck(), Walk(), {});
  ASSERT_TRUE(grid.ok());
  Result<planning::Skeleton> skeleton = planning::BuildSkeleton(*grid, {}, {});
  ASSERT_TRUE(skeleton.ok());
  const planning::ClearanceMap map = planning::ComputeClearance(*grid);
  planning::PathOptions o;
  o.clearance_m = 0.2;
  Result<planning::PlannedPath> path =
      planning::PlanPath(*grid, map, *skeleton, {1, 1}, {12, 3}, o);
  ASSERT_TRUE(path.ok()) << path.status().message();
  EXPECT_GE(path->waypoints_m.size(), 3u) << "it bends through the door and the manhole";
  EXPECT_GE(path->min_clearance_m, 0.2);
  EXPECT_LT(path->length_m, 14.0);
  for (size_t k = 1; k < path->waypoints_m.size(); ++k)
    for (double t = 0; t <= 1; t += 0.01) {
      const Eigen::Vector2d p =
          path->waypoints_m[k - 1] + t * (path->waypoints_m[k] - path->waypoints_m[k - 1]);
      EXPECT_GE(DistanceToWalls(p), 0.2) << "at " << p.transpose();
    }
  // 0.3 m passes the 0.8 m door, not the 0.6 m manhole.
  o.clearance_m = 0.3;
  EXPECT_TRUE(planning::PlanPath(*grid, map, *skeleton, {1, 1}, {8, 3}, o).ok());
  Result<planning::PlannedPath> blocked =
      planning::PlanPath(*grid, map, *skeleton, {1, 1}, {12, 3}, o);
  ASSERT_FALSE(blocked.ok());
  EXPECT_EQ(blocked.status().code(), StatusCode::kNotFound);
  EXPECT_NE(blocked.status().message().find("not reachable"), std::string::npos);
  // Ends off the free space are named.
  Result<planning::PlannedPath> off = planning::PlanPath(*grid, map, *skeleton, {-3, 1}, {8, 3}, o);
  ASSERT_FALSE(off.ok());
  EXPECT_NE(off.status().message().find("start"), std::string::npos);
}

TEST(Planning, PathsCrossDecksWhereTheWalkWent) {
  // The same deck again 3 m up; the walk crosses deck 1, climbs at x = 12,
  // and walks back along deck 2.
  PointCloud two = Deck();
  const size_t n = two.size();
  for (size_t i = 0; i < n; ++i) two.xyz_m.push_back(two.xyz_m[i] + Eigen::Vector3f(0, 0, 3));
  std::vector<StampedPose> walk;
  auto step = [&](double x, double z) {
    StampedPose p;
    p.stamp_s = double(walk.size());
    p.T_world_lidar.translation() = Eigen::Vector3d(x, 2.0, z);
    walk.push_back(p);
  };
  for (double x = 1; x <= 12; x += 0.1) step(x, 1.4);
  for (double z = 1.5; z < 4.4; z += 0.1) step(12, z);
  for (double x = 12; x >= 1; x -= 0.1) step(x, 4.4);
  std::vector<Eigen::Vector2d> lower, upper;
  for (const StampedPose& p : walk) {
    const Eigen::Vector3d t = p.T_world_lidar.translation();
    if (t.z() < 2.9) lower.push_back(t.head<2>());
    if (t.z() > 3.0) upper.push_back(t.head<2>());
  }
  planning::DeckSliceOptions up;
  up.floor_z_m = 3.0;
  Result<planning::DeckGrid> a = planning::SliceDeck(two, lower, {}),
                             b = planning::SliceDeck(two, upper, up);
  ASSERT_TRUE(a.ok() && b.ok());
  Result<planning::Skeleton> sa = planning::BuildSkeleton(*a, {}, {}),
                             sb = planning::BuildSkeleton(*b, {}, {});
  ASSERT_TRUE(sa.ok() && sb.ok());
  const planning::ClearanceMap ca = planning::ComputeClearance(*a),
                               cb = planning::ComputeClearance(*b);
  planning::PathOptions o;
  o.clearance_m = 0.2;
  Result<planning::MultiDeckPath> path =
      planning::PlanAcrossDecks({&*a, &ca, &*sa}, {&*b, &cb, &*sb}, walk, {1, 1}, {2, 3}, o);
  ASSERT_TRUE(path.ok()) << path.status().message();
  EXPECT_NEAR(path->waypoints_m.front().z(), 0.9, 1e-9);
  EXPECT_NEAR(path->waypoints_m.back().z(), 3.9, 1e-9);
  // The climb between the decks' bands (z 2.9 to 3.0), as the walk went.
  EXPECT_GT(path->climb_length_m, 0.1);
  EXPECT_LT(path->climb_length_m, 1.0);
  EXPECT_GT(path->length_m, 20.0) << "to the climb at x = 12 and back";
  double highest_x = 0;
  for (const Eigen::Vector3d& p : path->waypoints_m) highest_x = std::max(highest_x, p.x());
  EXPECT_NEAR(highest_x, 12.0, 0.3);
  // A walk that stayed on deck 1 does not connect the decks.
  std::vector<StampedPose> flat(walk.begin(), walk.begin() + 100);
  Result<planning::MultiDeckPath> none =
      planning::PlanAcrossDecks({&*a, &ca, &*sa}, {&*b, &cb, &*sb}, flat, {1, 1}, {2, 3}, o);
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.status().message().find("never went"), std::string::npos);
}

TEST(Planning, BadSlicesAreNamed) {
  planning::DeckSliceOptions o;
  o.slice_min_above_floor_m = 1.5;
  o.slice_max_above_floor_m = 1.0;
  EXPECT_EQ(planning::SliceDeck(Deck(), Walk(), o).status().code(), StatusCode::kInvalidArgument);
  o = {};
  o.floor_z_m = 40;
  Result<planning::DeckGrid> none = planning::SliceDeck(Deck(), Walk(), o);
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.status().message().find("floor height"), std::string::npos);
  for (const auto& [floor_z, cell, needle] :
       {std::tuple{double(NAN), 0.05, "floor_z_m must be a finite"},
        std::tuple{double(INFINITY), 0.05, "floor_z_m must be a finite"},
        std::tuple{0.0, 1e-300, "cell_m must be in"}, std::tuple{0.0, 1e300, "cell_m must be in"},
        std::tuple{0.0, double(NAN), "cell_m must be in"}}) {
    o = {};
    o.floor_z_m = floor_z, o.cell_m = cell;
    const Status s = o.Validate();
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << floor_z << " " << cell;
    EXPECT_NE(s.message().find(needle), std::string::npos) << s.message();
    EXPECT_EQ(planning::SliceDeck(Deck(), Walk(), o).status().message(), s.message());
  }
}

}  // namespace
}  // namespace hazmap
