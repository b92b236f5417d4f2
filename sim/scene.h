// The simulator's scene: axis-aligned solid boxes and cylinders, each with a
// surface class, an instance id and a colour, plus the compartments and
// openings they form. Ray casting and nearest-surface distance go through a
// bounding-volume hierarchy; both are exact for these shapes.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace hazmap::sim {

// Surface classes (ids are stable: sessions' classes.json and label masks use them).
enum ClassId : uint16_t {
  kNone = 0,
  kBulkhead = 1,
  kDeck,
  kDeckhead,
  kDoor,
  kHatch,  // hatch or manhole frame
  kPipe,
  kInsulation,
  kCableTray,
  kValve,
  kTank,
  kLadder,
  kRailing,
  kMachinery,
  kElectricalPanel,
  kLightFixture,
  kVentDuct,
  kHullPlating,
  kStiffener,
  kFlange,
  kCoating,
  kWindow,
  kOther,
  kClassCount
};

struct ClassInfo {
  uint16_t id;
  const char* name;
  Eigen::Vector3f color;  // display and base albedo, linear 0..1
  float reflectivity;     // lidar intensity factor 0..1
};
// All classes 1..kClassCount-1, in id order.
const std::vector<ClassInfo>& Classes();

struct Primitive {
  enum class Shape : uint8_t { kBox, kCylinder };
  Shape shape = Shape::kBox;
  Eigen::Vector3d lo_m = Eigen::Vector3d::Zero();  // bounds; a cylinder fills its bounds'
  Eigen::Vector3d hi_m = Eigen::Vector3d::Zero();  // inscribed circle across `axis`
  int axis = 2;                                    // cylinder axis: 0 x, 1 y, 2 z
  uint16_t class_id = kOther;
  uint32_t instance_id = 0;
  Eigen::Vector3f color = Eigen::Vector3f::Constant(0.5f);  // albedo, linear 0..1
  uint8_t texture = 0;  // 0 plain, 1 checker, 2 vertical stripes, 3 speckle
};

struct Compartment {
  std::string name;
  std::string kind;  // engine_room, cargo_hold, cabin, corridor, ballast_tank, landing, ...
  int deck = 0;
  Eigen::Vector3d lo_m, hi_m;  // free interior (floor to deckhead, wall to wall)
};

struct Opening {
  std::string kind;  // door, manhole, passage, stair
  Eigen::Vector3d center_m;
  double width_m = 0, height_m = 0;
  int normal_axis = 0;     // axis the opening is crossed along
  int from = -1, to = -1;  // compartment indices
};

struct Hit {
  double range_m = 0;  // along the unit direction
  uint32_t primitive = 0;
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();  // outward unit normal at the hit
};

class Scene {
 public:
  std::vector<Primitive> primitives;
  std::vector<Compartment> compartments;
  std::vector<Opening> openings;

  // Builds the acceleration structure; call after the vectors are final.
  void Build();

  // Nearest hit along origin + t * dir (dir unit) with min_m < t <= max_m.
  std::optional<Hit> Raycast(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                             double min_m, double max_m) const;
  // The same by testing every primitive: the reference for tests.
  std::optional<Hit> RaycastBruteForce(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                                       double min_m, double max_m) const;

  struct Nearest {
    double distance_m = 0;
    uint32_t primitive = 0;
  };
  // Distance from p to the nearest primitive surface, if one is within max_m.
  std::optional<Nearest> NearestSurface(const Eigen::Vector3d& p, double max_m) const;

  // Albedo of primitive `i` at surface point p (texture applied), linear 0..1.
  Eigen::Vector3f ColorAt(uint32_t i, const Eigen::Vector3d& p) const;
  // Index of the compartment whose interior holds p, or -1.
  int CompartmentAt(const Eigen::Vector3d& p) const;
  Eigen::Vector3d bounds_lo() const;
  Eigen::Vector3d bounds_hi() const;

 private:
  struct Node {
    Eigen::Vector3d lo = Eigen::Vector3d::Zero(), hi = Eigen::Vector3d::Zero();
    uint32_t first = 0, count = 0;  // leaf: primitives order_[first, first + count)
    uint32_t right = 0;             // inner (count 0): left child is the next node
  };
  std::vector<Node> nodes_;
  std::vector<uint32_t> order_;
  uint32_t BuildNode(uint32_t begin, uint32_t end, int depth);
};

// Exact distance from p to the surface of a primitive (inside or outside).
double SurfaceDistance(const Primitive& prim, const Eigen::Vector3d& p);
// Ray against one primitive: nearest entry with t in (min_m, max_m].
std::optional<Hit> IntersectPrimitive(const Primitive& prim, const Eigen::Vector3d& origin,
                                      const Eigen::Vector3d& dir, double min_m, double max_m);

}  // namespace hazmap::sim
