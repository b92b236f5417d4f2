#include "sim/ship.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "sim/rng.h"

namespace hazmap::sim {
namespace {

using Eigen::Vector2d;
using Eigen::Vector3d;

constexpr double kPlate = 0.05;  // plate thickness of decks, bulkheads and hull, m
constexpr double kDoorWidth = 0.8, kDoorHeight = 1.9;
constexpr double kManholeWidth = 0.6, kManholeHeight = 0.8, kManholeSill = 0.45;
constexpr double kStairRun = 2.6, kStairWidth = 0.9;
constexpr double kCrouch = 0.85;  // rig height while passing a manhole

// A rectangle in some plane's (u, v) coordinates.
struct Rect {
  double u0, u1, v0, v1;
  bool Overlaps(const Rect& o) const { return u0 < o.u1 && o.u0 < u1 && v0 < o.v1 && o.v0 < v1; }
};

// `r` minus the holes, as disjoint rectangles.
std::vector<Rect> Subtract(const Rect& r, const std::vector<Rect>& holes, size_t from = 0) {
  for (size_t i = from; i < holes.size(); ++i) {
    const Rect& h = holes[i];
    if (!r.Overlaps(h)) continue;
    std::vector<Rect> pieces;
    if (h.u0 > r.u0) pieces.push_back({r.u0, h.u0, r.v0, r.v1});
    if (h.u1 < r.u1) pieces.push_back({h.u1, r.u1, r.v0, r.v1});
    const double a = std::max(r.u0, h.u0), b = std::min(r.u1, h.u1);
    if (h.v0 > r.v0) pieces.push_back({a, b, r.v0, h.v0});
    if (h.v1 < r.v1) pieces.push_back({a, b, h.v1, r.v1});
    std::vector<Rect> out;
    for (const Rect& p : pieces) {
      std::vector<Rect> sub = Subtract(p, holes, i + 1);
      out.insert(out.end(), sub.begin(), sub.end());
    }
    return out;
  }
  return {r};
}

struct SideRoom {
  std::string kind;
  double x0, x1;  // wall centre lines
  int side;       // +1 port (y > 0), -1 starboard
  int compartment = -1;
  double door_x = 0;
  bool manhole_from_previous = false;
};

class Builder {
 public:
  Builder(const ShipOptions& o, uint64_t seed) : o_(o), rng_(Rng::For(seed, 1)) {}

  ShipLayout Build();

 private:
  const ShipOptions& o_;
  Rng rng_;
  ShipLayout out_;
  uint32_t next_instance_ = 1;

  double Z0(int deck) const { return deck * o_.deck_height_m; }
  double Z1(int deck) const { return (deck + 1) * o_.deck_height_m - kPlate; }
  double HalfBeam() const { return 0.5 * o_.beam_m; }
  double Xe() const { return std::round(std::clamp(0.3 * o_.length_m, 5.0, 14.0)); }
  double CorridorX0() const { return Xe() + o_.landing_length_m; }
  double CorridorX1() const { return o_.length_m - o_.landing_length_m; }
  bool StairForward(int deck) const { return deck % 2 == 0; }  // stair from deck up to deck+1

  uint32_t Add(Primitive::Shape shape, const Vector3d& lo, const Vector3d& hi, uint16_t cls,
               int axis = 2, uint8_t texture = 0, uint32_t instance = 0) {
    Primitive p;
    p.shape = shape;
    p.lo_m = lo.cwiseMin(hi);
    p.hi_m = lo.cwiseMax(hi);
    p.axis = axis;
    p.class_id = cls;
    p.instance_id = instance ? instance : next_instance_++;
    const float tint = float(rng_.Uniform(0.9, 1.1));
    p.color = (Classes()[cls - 1].color * tint).cwiseMin(1.0f);
    p.texture = texture;
    out_.scene.primitives.push_back(p);
    return p.instance_id;
  }
  uint32_t Box(const Vector3d& lo, const Vector3d& hi, uint16_t cls, uint8_t texture = 0,
               uint32_t instance = 0) {
    return Add(Primitive::Shape::kBox, lo, hi, cls, 2, texture, instance);
  }
  // Cylinder along `axis` with centre line through c, from a0 to a1 along the axis.
  uint32_t Cylinder(int axis, const Vector3d& c, double r, double a0, double a1, uint16_t cls,
                    uint32_t instance = 0) {
    Vector3d lo = c - Vector3d::Constant(r), hi = c + Vector3d::Constant(r);
    lo[axis] = a0;
    hi[axis] = a1;
    return Add(Primitive::Shape::kCylinder, lo, hi, cls, axis, 0, instance);
  }

  // A plate of thickness kPlate centred on `plane` across `normal_axis`, with holes,
  // all pieces one instance.
  void Plate(int normal_axis, double plane, const Rect& r, const std::vector<Rect>& holes,
             uint16_t cls, uint8_t texture = 0) {
    const int u = normal_axis == 2 ? 0 : (normal_axis == 0 ? 1 : 0);
    const int v = normal_axis == 2 ? 1 : 2;
    const uint32_t instance = next_instance_++;
    for (const Rect& piece : Subtract(r, holes)) {
      if (piece.u1 - piece.u0 < 1e-6 || piece.v1 - piece.v0 < 1e-6) continue;
      Vector3d lo, hi;
      lo[normal_axis] = plane - 0.5 * kPlate;
      hi[normal_axis] = plane + 0.5 * kPlate;
      lo[u] = piece.u0;
      hi[u] = piece.u1;
      lo[v] = piece.v0;
      hi[v] = piece.v1;
      Box(lo, hi, cls, texture, instance);
    }
  }

  int AddCompartment(const std::string& name, const std::string& kind, int deck, Vector3d lo,
                     Vector3d hi) {
    out_.scene.compartments.push_back({name, kind, deck, lo, hi});
    return int(out_.scene.compartments.size()) - 1;
  }
  void AddOpening(const std::string& kind, const Vector3d& c, double w, double h, int axis,
                  int from, int to) {
    out_.scene.openings.push_back({kind, c, w, h, axis, from, to});
  }

  std::vector<SideRoom> PlanSide(int deck, int side);
  void Structure(int deck, std::vector<SideRoom>* rooms, int* aft, int* corridor, int* land_aft,
                 int* land_fwd);
  void Stair(int deck, int land_lo, int land_hi);
  std::vector<Waypoint> RoomLoop(const Compartment& c, int into_axis, double into_sign);
  void Furnish(int compartment, const std::vector<Waypoint>& path);
  void CorridorFittings(int deck, int corridor);
  void HullFittings(const Compartment& c, int side);

  bool Clear(const Vector3d& lo, const Vector3d& hi, const std::vector<Waypoint>& path,
             double margin) const;
};

std::vector<SideRoom> Builder::PlanSide(int deck, int side) {
  struct Kind {
    const char* name;
    double min_len, max_len;
  };
  std::vector<Kind> kinds;
  if (deck == 0 && side > 0) kinds = {{"cargo_hold", 7, 12}, {"store", 3, 4.5}};
  if (deck == 0 && side < 0) kinds = {{"store", 3.5, 4.5}, {"ballast_tank", 3.5, 5}};
  if (deck > 0) kinds = {{"cabin", 3, 4.2}, {"cabin", 3, 4.2}, {"electrical_room", 3, 4}};
  std::vector<SideRoom> rooms;
  double x = CorridorX0();
  const double end = CorridorX1();
  size_t k = 0;
  while (end - x > 2.4) {
    const Kind& kind = kinds[k % kinds.size()];
    double len = rng_.Uniform(kind.min_len, kind.max_len);
    if (end - (x + len) < 2.4) len = end - x;
    SideRoom r{kind.name, x, x + len, side};
    if (r.kind == "ballast_tank") {
      // Reached through a manhole from the store before it; a tank first in the row is a store.
      if (rooms.empty() || rooms.back().kind != "store")
        r.kind = "store";
      else
        r.manhole_from_previous = true;
    }
    rooms.push_back(r);
    x += len;
    ++k;
  }
  return rooms;
}

bool Builder::Clear(const Vector3d& lo, const Vector3d& hi, const std::vector<Waypoint>& path,
                    double margin) const {
  for (size_t i = 0; i + 1 < path.size(); ++i) {
    const Vector2d a = path[i].floor_m.head<2>(), b = path[i + 1].floor_m.head<2>();
    for (int s = 0; s <= 20; ++s) {
      const Vector2d p = a + (b - a) * (s / 20.0);
      if (p.x() > lo.x() - margin && p.x() < hi.x() + margin && p.y() > lo.y() - margin &&
          p.y() < hi.y() + margin)
        return false;
    }
  }
  return true;
}

// A loop from `entry` (just inside the opening) around the room and back.
std::vector<Waypoint> Builder::RoomLoop(const Compartment& c, int into_axis, double into_sign) {
  std::vector<Waypoint> w;
  const double z = c.lo_m.z();
  auto at = [&](double x, double y) {
    Waypoint p;
    p.floor_m = {x, y, z};
    p.speed_mps = 0.4;
    return p;
  };
  const double dx = c.hi_m.x() - c.lo_m.x(), dy = c.hi_m.y() - c.lo_m.y();
  const double mx = std::min(1.0, 0.3 * dx), my = std::min(1.0, 0.3 * dy);
  const double x0 = c.lo_m.x() + mx, x1 = c.hi_m.x() - mx, y0 = c.lo_m.y() + my,
               y1 = c.hi_m.y() - my;
  if (dx < 2.6 || dy < 2.6) {
    w.push_back(at(0.5 * (x0 + x1), 0.5 * (y0 + y1)));
    return w;
  }
  // Far corners relative to the entry, then the near corner on the other side.
  const int across = into_axis == 0 ? 1 : 0;
  auto corner = [&](double depth, double lateral) {
    Vector2d p;
    p[into_axis] = into_sign > 0
                       ? (into_axis == 0 ? x0 + depth * (x1 - x0) : y0 + depth * (y1 - y0))
                       : (into_axis == 0 ? x1 - depth * (x1 - x0) : y1 - depth * (y1 - y0));
    const double lo = across == 0 ? x0 : y0, hi = across == 0 ? x1 : y1;
    p[across] = lo + lateral * (hi - lo);
    return at(p.x(), p.y());
  };
  const bool left_first = rng_.Chance(0.5);
  w.push_back(corner(0.55, left_first ? 0.15 : 0.85));
  w.push_back(corner(1.0, left_first ? 0.2 : 0.8));
  w.push_back(corner(1.0, left_first ? 0.8 : 0.2));
  w.push_back(corner(0.45, left_first ? 0.85 : 0.15));
  return w;
}

void Builder::Furnish(int ci, const std::vector<Waypoint>& path) {
  const Compartment c = out_.scene.compartments[ci];
  const double z0 = c.lo_m.z(), z1 = c.hi_m.z();
  auto try_place = [&](Vector3d size, uint16_t cls, int tries, bool cylinder) {
    for (int t = 0; t < tries; ++t) {
      const double sx = size.x(), sy = size.y();
      if (c.hi_m.x() - c.lo_m.x() < sx + 0.4 || c.hi_m.y() - c.lo_m.y() < sy + 0.4) return false;
      const double x = rng_.Uniform(c.lo_m.x() + 0.2, c.hi_m.x() - 0.2 - sx);
      const double y = rng_.Uniform(c.lo_m.y() + 0.2, c.hi_m.y() - 0.2 - sy);
      const Vector3d lo(x, y, z0), hi(x + sx, y + sy, z0 + size.z());
      if (!Clear(lo, hi, path, 0.65)) continue;
      bool overlaps = false;
      for (const Primitive& p : out_.scene.primitives) {
        if (p.class_id == kMachinery || p.class_id == kTank || p.class_id == kOther) {
          if ((lo.array() < p.hi_m.array() + 0.15).all() &&
              (p.lo_m.array() - 0.15 < hi.array()).all()) {
            overlaps = true;
            break;
          }
        }
      }
      if (overlaps) continue;
      if (cylinder) {
        const double r = 0.5 * std::min(sx, sy);
        Cylinder(2, Vector3d(x + 0.5 * sx, y + 0.5 * sy, 0), r, z0, z0 + size.z(), cls);
        // A vertical ladder up the tank's side: rungs every 0.3 m.
        if (size.z() > 1.5) {
          const uint32_t ladder = next_instance_++;
          for (double rz = z0 + 0.3; rz < z0 + size.z() - 0.1; rz += 0.3)
            Cylinder(1, Vector3d(x + 0.5 * sx, 0, rz), 0.015, y + 0.5 * sy - r - 0.15,
                     y + 0.5 * sy - r, kLadder, ladder);
        }
      } else {
        Box(lo, hi, cls, cls == kMachinery ? 3 : 0);
        if (cls == kMachinery) {
          // Piping on top of the block and a flange on it.
          const double pr = rng_.Uniform(0.05, 0.1);
          const Vector3d pc(x + 0.5 * sx, y + 0.5 * sy, 0);
          Cylinder(2, pc, pr, hi.z(), z1 - 0.3, kPipe);
          Cylinder(2, pc, pr + 0.04, hi.z() + 0.3, hi.z() + 0.36, kFlange);
          Cylinder(2, pc + Vector3d(pr + 0.06, 0, 0), 0.04, hi.z() + 0.5, hi.z() + 0.62, kValve);
        }
      }
      return true;
    }
    return false;
  };
  const std::string& k = c.kind;
  if (k == "engine_room") {
    for (int i = 0; i < 5; ++i)
      try_place({rng_.Uniform(1.2, 3.0), rng_.Uniform(1.0, 2.0), rng_.Uniform(1.0, 2.2)},
                kMachinery, 40, false);
    for (int i = 0; i < 2; ++i) {
      const double d = rng_.Uniform(0.9, 1.6);
      try_place({d, d, rng_.Uniform(1.6, 2.5)}, kTank, 40, true);
    }
    try_place({0.6, 0.4, 1.9}, kElectricalPanel, 30, false);
  } else if (k == "cargo_hold") {
    for (int i = 0; i < 3; ++i) {
      const double d = rng_.Uniform(1.0, 1.8);
      try_place({d, d, rng_.Uniform(1.5, 2.6)}, kTank, 30, true);
    }
    for (int i = 0; i < 3; ++i)
      try_place({rng_.Uniform(0.8, 1.5), rng_.Uniform(0.8, 1.5), rng_.Uniform(0.6, 1.4)}, kOther,
                30, false);
  } else if (k == "cabin") {
    try_place({2.0, 0.9, 0.6}, kOther, 30, false);   // bunk
    try_place({0.6, 0.6, 1.9}, kOther, 30, false);   // locker
    try_place({1.0, 0.6, 0.75}, kOther, 30, false);  // desk
  } else if (k == "electrical_room") {
    for (int i = 0; i < 3; ++i) try_place({0.8, 0.5, 2.0}, kElectricalPanel, 30, false);
  } else if (k == "store" || k == "mess") {
    for (int i = 0; i < 3; ++i)
      try_place({rng_.Uniform(0.6, 1.4), rng_.Uniform(0.5, 1.0), rng_.Uniform(0.7, 1.8)}, kOther,
                30, false);
  } else if (k == "ballast_tank") {
    // Web frames on the floor and a suction pipe.
    for (double x = c.lo_m.x() + 0.7; x < c.hi_m.x() - 0.3; x += 0.7)
      Box({x, c.lo_m.y(), z0}, {x + 0.03, c.hi_m.y(), z0 + 0.12}, kStiffener);
    Cylinder(0, Vector3d(0, c.lo_m.y() + 0.3, z0 + 0.25), 0.08, c.lo_m.x(), c.hi_m.x(), kPipe);
  }
  // Lights and a vent on the deckhead.
  // (On landings off the centre line, where the stairs rise through the deck.)
  const uint32_t lights = next_instance_++;
  const double ly = k == "landing" ? c.lo_m.y() + 1.0 : 0.5 * (c.lo_m.y() + c.hi_m.y());
  for (double x = c.lo_m.x() + 1.2; x < c.hi_m.x() - 0.8; x += 2.5)
    Box({x, ly - 0.08, z1 - 0.08}, {x + 0.6, ly + 0.08, z1}, kLightFixture, 0, lights);
  if (k != "cabin" && k != "ballast_tank" && c.hi_m.x() - c.lo_m.x() > 2.0) {
    const double y = c.lo_m.y() + 0.3;
    Box({c.lo_m.x() + 0.1, y, z1 - 0.35}, {c.hi_m.x() - 0.1, y + 0.4, z1 - 0.05}, kVentDuct);
  }
  // A painted patch on the far wall and an insulated pipe run under the deckhead.
  if (rng_.Chance(0.6) && c.hi_m.y() - c.lo_m.y() > 1.6) {
    // On the aft wall, clear of doors and manholes.
    const double y = rng_.Uniform(c.lo_m.y() + 0.2, c.hi_m.y() - 1.4);
    const Vector3d lo(c.lo_m.x(), y, z0 + 0.8), hi(c.lo_m.x() + 0.006, y + 1.2, z0 + 1.8);
    bool clear = true;
    for (const Opening& o : out_.scene.openings)
      clear &= ((o.center_m.array() < lo.array() - 0.8) || (o.center_m.array() > hi.array() + 0.8))
                   .any();
    if (clear) Box(lo, hi, kCoating, 1);
  }
  if (k == "engine_room" || k == "cargo_hold" || k == "store") {
    const double y = c.hi_m.y() - 0.35, z = z1 - 0.25;
    Cylinder(0, Vector3d(0, y, z), 0.06, c.lo_m.x(), c.hi_m.x(), kPipe);
    const double a = c.lo_m.x() + 0.3 * (c.hi_m.x() - c.lo_m.x());
    Cylinder(0, Vector3d(0, y, z), 0.12, a, a + 1.5, kInsulation);
  }
}

void Builder::HullFittings(const Compartment& c, int side) {
  // Frames (stiffeners) on the hull plating every 0.7 m; a porthole in cabins.
  const double yw = side > 0 ? c.hi_m.y() : c.lo_m.y();
  const uint32_t frames = next_instance_++;
  for (double x = std::ceil(c.lo_m.x() / 0.7) * 0.7; x < c.hi_m.x() - 0.1; x += 0.7)
    Box({x, yw, c.lo_m.z()}, {x + 0.06, yw - side * 0.12, c.hi_m.z()}, kStiffener, 0, frames);
  if (c.kind == "cabin") {
    const double x = 0.5 * (c.lo_m.x() + c.hi_m.x()) + 0.35;
    Cylinder(1, Vector3d(x, 0, c.lo_m.z() + 1.5), 0.2, yw - side * 0.01, yw, kWindow);
  }
}

void Builder::CorridorFittings(int deck, int ci) {
  const Compartment& c = out_.scene.compartments[ci];
  const double z1 = c.hi_m.z();
  const double x0 = c.lo_m.x(), x1 = c.hi_m.x();
  // Two pipes with flanges and a valve, a cable tray, lights.
  for (int i = 0; i < 2; ++i) {
    const double y = c.hi_m.y() - 0.12 - 0.18 * i, z = z1 - 0.12 - 0.1 * i, r = 0.04 + 0.02 * i;
    Cylinder(0, Vector3d(0, y, z), r, x0, x1, kPipe);
    for (double x = x0 + 1.5; x < x1 - 0.2; x += 3.0)
      Cylinder(0, Vector3d(0, y, z), r + 0.03, x, x + 0.05, kFlange);
    if (deck == 0 && i == 1) {
      const double a = x0 + 0.4 * (x1 - x0);
      Cylinder(0, Vector3d(0, y, z), r + 0.05, a, a + 2.0, kInsulation);
    }
  }
  Cylinder(2, Vector3d(0.5 * (x0 + x1), c.hi_m.y() - 0.12, 0), 0.035, z1 - 0.3, z1 - 0.15, kValve);
  Box({x0, c.lo_m.y() + 0.05, z1 - 0.18}, {x1, c.lo_m.y() + 0.4, z1 - 0.13}, kCableTray);
  const uint32_t lights = next_instance_++;
  for (double x = x0 + 1.0; x < x1 - 0.6; x += 3.0)
    Box({x, -0.08, z1 - 0.07}, {x + 0.6, 0.08, z1}, kLightFixture, 0, lights);
  // A panel on the starboard wall where no door is.
  for (double x = x0 + 0.5; x < x1 - 1.1; x += 0.5) {
    bool clear = true;
    for (const Opening& o : out_.scene.openings)
      clear &= o.kind != "door" || std::abs(o.center_m.z() - (c.lo_m.z() + 0.95)) > 0.5 ||
               o.center_m.x() < x - 0.6 || o.center_m.x() > x + 1.2;
    if (!clear) continue;
    Box({x, c.lo_m.y(), c.lo_m.z() + 1.0}, {x + 0.6, c.lo_m.y() + 0.15, c.lo_m.z() + 1.7},
        kElectricalPanel);
    break;
  }
}

// Steps, stepped hand rails and a railed hatch opening from `deck` up to deck + 1.
void Builder::Stair(int deck, int land_lo, int land_hi) {
  const Compartment lo_c = out_.scene.compartments[land_lo];
  const bool fwd = StairForward(deck);
  const double z0 = Z0(deck), h = o_.deck_height_m;
  // The stair rises toward the ship's end: +x at the forward landing, -x aft.
  const double sx0 = fwd ? lo_c.lo_m.x() + 0.6 : lo_c.hi_m.x() - 0.6;
  const double dir = fwd ? 1.0 : -1.0;
  const int steps = 12;
  const uint32_t stair = next_instance_++, rail = next_instance_++;
  for (int i = 0; i < steps - 1; ++i) {
    const double xa = sx0 + dir * kStairRun * i / steps,
                 xb = sx0 + dir * kStairRun * (i + 1) / steps;
    const double zt = z0 + h * (i + 1) / steps;
    Box({xa, -0.5 * kStairWidth, zt - 0.04}, {xb, 0.5 * kStairWidth, zt}, kLadder, 0, stair);
    for (double y : {-0.5, 0.5})
      Cylinder(0, Vector3d(0, y * (kStairWidth + 0.1), zt + 0.9), 0.02, std::min(xa, xb),
               std::max(xa, xb), kRailing, rail);
  }
  // The hatch in the deck above, with a railing on three sides.
  const double hx0 = std::min(sx0 + dir * 0.3, sx0 + dir * (kStairRun + 0.1));
  const double hx1 = std::max(sx0 + dir * 0.3, sx0 + dir * (kStairRun + 0.1));
  const double zt = Z0(deck + 1);
  const uint32_t guard = next_instance_++;
  for (double y : {-0.62, 0.62}) {
    Cylinder(0, Vector3d(0, y, zt + 1.0), 0.025, hx0, hx1, kRailing, guard);
    Cylinder(0, Vector3d(0, y, zt + 0.5), 0.02, hx0, hx1, kRailing, guard);
    for (double x = hx0; x <= hx1 + 1e-9; x += (hx1 - hx0) / 3)
      Cylinder(2, Vector3d(x, y, 0), 0.025, zt, zt + 1.0, kRailing, guard);
  }
  const double xe = fwd ? hx0 : hx1;  // the end away from where the stair arrives
  Cylinder(1, Vector3d(xe, 0, zt + 1.0), 0.025, -0.62, 0.62, kRailing, guard);
  // Coaming round the hatch.
  const uint32_t coaming = next_instance_++;
  Box({hx0 - 0.05, -0.6, zt}, {hx0, 0.6, zt + 0.1}, kHatch, 0, coaming);
  Box({hx1, -0.6, zt}, {hx1 + 0.05, 0.6, zt + 0.1}, kHatch, 0, coaming);
  AddOpening("stair", Vector3d(0.5 * (hx0 + hx1), 0, zt), 1.1, hx1 - hx0, 2, land_lo, land_hi);
}

void Builder::Structure(int deck, std::vector<SideRoom>* rooms, int* aft, int* corridor,
                        int* land_aft, int* land_fwd) {
  const double z0 = Z0(deck), z1 = Z1(deck), hb = HalfBeam(), cw = 0.5 * o_.corridor_width_m;
  const double L = o_.length_m, xe = Xe(), cx0 = CorridorX0(), cx1 = CorridorX1();
  const double t = 0.5 * kPlate;
  const std::string d = "deck" + std::to_string(deck + 1);
  *aft = AddCompartment(d + (deck == 0 ? " engine room" : " mess"),
                        deck == 0 ? "engine_room" : "mess", deck, {0, -hb, z0}, {xe - t, hb, z1});
  *land_aft =
      AddCompartment(d + " aft landing", "landing", deck, {xe + t, -hb, z0}, {cx0 - t, hb, z1});
  *land_fwd =
      AddCompartment(d + " forward landing", "landing", deck, {cx1 + t, -hb, z0}, {L, hb, z1});
  *corridor = AddCompartment(d + " corridor", "corridor", deck, {cx0 - t, -cw + t, z0},
                             {cx1 + t, cw - t, z1});
  AddOpening("door", {xe, 0, z0 + 0.5 * kDoorHeight}, kDoorWidth, kDoorHeight, 0, *aft, *land_aft);
  AddOpening("passage", {cx0, 0, z0 + 1.5}, o_.corridor_width_m, z1 - z0, 0, *land_aft, *corridor);
  AddOpening("passage", {cx1, 0, z0 + 1.5}, o_.corridor_width_m, z1 - z0, 0, *corridor, *land_fwd);

  // Hull plating, end bulkheads.
  for (int s : {-1, 1}) Plate(1, s * (hb + t), {-kPlate, L + kPlate, z0, z1}, {}, kHullPlating);
  Plate(0, -t, {-hb, hb, z0, z1}, {}, kBulkhead);
  Plate(0, L + t, {-hb, hb, z0, z1}, {}, kBulkhead);
  // Engine room / mess bulkhead with its door.
  Plate(0, xe, {-hb, hb, z0, z1}, {{-0.5 * kDoorWidth, 0.5 * kDoorWidth, z0, z0 + kDoorHeight}},
        kBulkhead);
  Box({xe + t + 0.05, 0.5 * kDoorWidth + 0.02, z0},
      {xe + t + 0.09, 0.5 * kDoorWidth + 0.82, z0 + kDoorHeight}, kDoor);

  // Side rooms along the corridor, one row per side.
  for (int side : {1, -1}) {
    std::vector<SideRoom> row = PlanSide(deck, side);
    std::vector<Rect> doors;
    for (size_t i = 0; i < row.size(); ++i) {
      SideRoom& r = row[i];
      const double ylo = side > 0 ? cw + t : -hb, yhi = side > 0 ? hb : -cw - t;
      r.compartment =
          AddCompartment(d + " " + r.kind + " " + (side > 0 ? "P" : "S") + std::to_string(i + 1),
                         r.kind, deck, {r.x0 + t, ylo, z0}, {r.x1 - t, yhi, z1});
      if (!r.manhole_from_previous) {
        r.door_x = 0.5 * (r.x0 + r.x1);
        doors.push_back(
            {r.door_x - 0.5 * kDoorWidth, r.door_x + 0.5 * kDoorWidth, z0, z0 + kDoorHeight});
        AddOpening("door", {r.door_x, side * cw, z0 + 0.5 * kDoorHeight}, kDoorWidth, kDoorHeight,
                   1, *corridor, r.compartment);
        // The open door leaf, held back against the bulkhead inside the room.
        const double yl = side * (cw + t + 0.05);
        Box({r.door_x + 0.5 * kDoorWidth + 0.02, yl, z0},
            {r.door_x + 0.5 * kDoorWidth + 0.82, yl + side * 0.04, z0 + kDoorHeight}, kDoor);
      }
      // Transverse bulkhead at the room's aft end (the first one closes the landing).
      std::vector<Rect> holes;
      if (r.manhole_from_previous) {
        const double yc = 0.5 * (ylo + yhi);
        holes.push_back({yc - 0.5 * kManholeWidth, yc + 0.5 * kManholeWidth, z0 + kManholeSill,
                         z0 + kManholeSill + kManholeHeight});
        AddOpening("manhole", {r.x0, yc, z0 + kManholeSill + 0.5 * kManholeHeight}, kManholeWidth,
                   kManholeHeight, 0, row[i - 1].compartment, r.compartment);
        const uint32_t ring = next_instance_++;
        const Rect& m = holes.back();
        for (double dx : {-1.0, 1.0}) {
          const double xa = r.x0 + dx * t, xb = r.x0 + dx * (t + 0.05);
          Box({xa, m.u0 - 0.06, m.v0 - 0.06}, {xb, m.u1 + 0.06, m.v0}, kHatch, 0, ring);
          Box({xa, m.u0 - 0.06, m.v1}, {xb, m.u1 + 0.06, m.v1 + 0.06}, kHatch, 0, ring);
          Box({xa, m.u0 - 0.06, m.v0}, {xb, m.u0, m.v1}, kHatch, 0, ring);
          Box({xa, m.u1, m.v0}, {xb, m.u1 + 0.06, m.v1}, kHatch, 0, ring);
        }
      }
      Plate(0, r.x0, {ylo, yhi, z0, z1}, holes, kBulkhead);
    }
    Plate(0, row.back().x1, {side > 0 ? cw + t : -hb, side > 0 ? hb : -cw - t, z0, z1}, {},
          kBulkhead);
    Plate(1, side * cw, {cx0, cx1, z0, z1}, doors, kBulkhead, 2);
    rooms->insert(rooms->end(), row.begin(), row.end());
  }
}

ShipLayout Builder::Build() {
  const double L = o_.length_m, hb = HalfBeam();
  std::vector<std::vector<SideRoom>> rooms(o_.decks);
  std::vector<int> aft(o_.decks), corridor(o_.decks), land_aft(o_.decks), land_fwd(o_.decks);
  for (int k = 0; k < o_.decks; ++k)
    Structure(k, &rooms[k], &aft[k], &corridor[k], &land_aft[k], &land_fwd[k]);

  // Deck plates: the tank top, each deck with its stair hatch, the top deckhead.
  for (int k = 0; k <= o_.decks; ++k) {
    std::vector<Rect> holes;
    const double z = k * o_.deck_height_m - 0.5 * kPlate;  // plate centre
    if (k > 0 && k < o_.decks) {
      const int below = k - 1;
      const Compartment& lc =
          out_.scene.compartments[StairForward(below) ? land_fwd[below] : land_aft[below]];
      const double sx0 = StairForward(below) ? lc.lo_m.x() + 0.6 : lc.hi_m.x() - 0.6;
      const double dir = StairForward(below) ? 1.0 : -1.0;
      const double a = sx0 + dir * 0.3, b = sx0 + dir * (kStairRun + 0.1);
      holes.push_back({std::min(a, b), std::max(a, b), -0.55, 0.55});
    }
    // The plate's top face is the deck above, its bottom face the deckhead below:
    // two half-thickness slabs so that each face carries its own class.
    const Rect r{-kPlate, L + kPlate, -hb - kPlate, hb + kPlate};
    const uint32_t deck = next_instance_++, head = next_instance_++;
    for (const Rect& piece : Subtract(r, holes)) {
      if (k > 0)
        Box({piece.u0, piece.v0, z - 0.5 * kPlate}, {piece.u1, piece.v1, z}, kDeckhead, 0, head);
      if (k < o_.decks)
        Box({piece.u0, piece.v0, z}, {piece.u1, piece.v1, z + 0.5 * kPlate}, kDeck, 1, deck);
    }
  }
  for (int k = 0; k + 1 < o_.decks; ++k)
    Stair(k, StairForward(k) ? land_fwd[k] : land_aft[k],
          StairForward(k) ? land_fwd[k + 1] : land_aft[k + 1]);

  // The tour, planned before furnishing so that furniture keeps clear of it.
  std::vector<Waypoint>& tour = out_.tour;
  auto wp = [](double x, double y, double z, double speed, double h = 1.4) {
    Waypoint w;
    w.floor_m = {x, y, z};
    w.speed_mps = speed;
    w.rig_height_m = h;
    return w;
  };
  auto add = [&](const std::vector<Waypoint>& w) { tour.insert(tour.end(), w.begin(), w.end()); };
  const double xe = Xe(), cx0 = CorridorX0(), cx1 = CorridorX1(), h = o_.deck_height_m;
  // Where the stair from `deck` starts (sx0) and ends (sx1) along x.
  auto stair_x = [&](int deck, double* sx0, double* dir) {
    const bool fwd = StairForward(deck);
    *sx0 = fwd ? cx1 + 0.5 * kPlate + 0.6 : cx0 - 0.5 * kPlate - 0.6;
    *dir = fwd ? 1.0 : -1.0;
  };
  for (int k = 0; k < o_.decks; ++k) {
    const double z = Z0(k);
    // The aft room, entered from its landing and left the same way.
    auto aft_visit = [&] {
      const Compartment& c = out_.scene.compartments[aft[k]];
      std::vector<Waypoint> in = {wp(xe + 0.6, 0, z, 0.35), wp(xe, 0, z, 0.3),
                                  wp(xe - 0.7, 0, z, 0.35)};
      std::vector<Waypoint> path = in;
      std::vector<Waypoint> loop = RoomLoop(c, 0, -1.0);
      path.insert(path.end(), loop.begin(), loop.end());
      path.insert(path.end(), in.rbegin(), in.rend());
      Furnish(aft[k], path);
      return path;
    };
    // Round the middle of the aft landing (stairs or a hatch may be there).
    const std::vector<Waypoint> aft_to_corridor = {
        wp(xe + 1.0, -1.25, z, 0.4), wp(cx0 - 0.6, -1.25, z, 0.45), wp(cx0 - 0.45, 0, z, 0.4),
        wp(cx0 + 0.3, 0, z, 0.45)};
    const std::vector<Waypoint> corridor_to_aft(aft_to_corridor.rbegin(), aft_to_corridor.rend());
    auto side_visit = [&](const SideRoom& r, const SideRoom* tank) {
      const double cw = 0.5 * o_.corridor_width_m, s = r.side;
      const Compartment& c = out_.scene.compartments[r.compartment];
      std::vector<Waypoint> in = {wp(r.door_x, 0, z, 0.5), wp(r.door_x, s * cw, z, 0.3),
                                  wp(r.door_x, s * (cw + 0.7), z, 0.35)};
      std::vector<Waypoint> loop = RoomLoop(c, 1, s);
      std::vector<Waypoint> path = in;
      const size_t split = std::min<size_t>(2, loop.size());
      path.insert(path.end(), loop.begin(), loop.begin() + split);
      if (tank) {
        // Through the manhole in the forward bulkhead, round the tank and back.
        const Compartment& tc = out_.scene.compartments[tank->compartment];
        const double yc = 0.5 * (tc.lo_m.y() + tc.hi_m.y()), xm = tank->x0;
        const std::vector<Waypoint> m = {
            wp(xm - 1.1, yc, z, 0.35), wp(xm - 0.6, yc, z, 0.3, kCrouch),
            wp(xm, yc, z, 0.3, kCrouch), wp(xm + 0.6, yc, z, 0.3, kCrouch),
            wp(xm + 1.1, yc, z, 0.35)};
        std::vector<Waypoint> tank_path = m;
        std::vector<Waypoint> tloop = RoomLoop(tc, 0, 1.0);
        tank_path.insert(tank_path.end(), tloop.begin(), tloop.end());
        tank_path.insert(tank_path.end(), m.rbegin(), m.rend());
        Furnish(tank->compartment, tank_path);
        path.insert(path.end(), tank_path.begin(), tank_path.end());
      }
      path.insert(path.end(), loop.begin() + split, loop.end());
      path.insert(path.end(), in.rbegin(), in.rend());
      Furnish(r.compartment, path);
      return path;
    };
    auto rooms_in_order = [&](bool ascending) {
      std::vector<Waypoint> path;
      std::vector<const SideRoom*> order;
      for (const SideRoom& r : rooms[k])
        if (!r.manhole_from_previous) order.push_back(&r);
      std::sort(order.begin(), order.end(), [&](const SideRoom* a, const SideRoom* b) {
        return ascending ? a->door_x < b->door_x : a->door_x > b->door_x;
      });
      for (const SideRoom* r : order) {
        const SideRoom* tank = nullptr;
        for (size_t i = 0; i + 1 < rooms[k].size(); ++i)
          if (&rooms[k][i] == r && rooms[k][i + 1].manhole_from_previous) tank = &rooms[k][i + 1];
        std::vector<Waypoint> v = side_visit(*r, tank);
        path.insert(path.end(), v.begin(), v.end());
      }
      return path;
    };
    auto climb = [&] {
      double sx0, dir;
      stair_x(k, &sx0, &dir);
      const double end = dir > 0 ? cx1 - 0.3 : cx0 + 0.3, sx1 = sx0 + dir * kStairRun;
      return std::vector<Waypoint>{wp(end, 0, z, 0.45), wp(sx0 - dir * 0.6, 0, z, 0.35),
                                   wp(sx0 - dir * 0.1, 0, z, 0.3), wp(sx1, 0, z + h, 0.3),
                                   wp(sx1 + dir * 0.35, 0, z + h, 0.3)};
    };
    const bool up = k + 1 < o_.decks;
    if (k == 0) {
      std::vector<Waypoint> a = aft_visit();
      add(std::vector<Waypoint>(a.begin() + 3, a.end()));  // start inside the engine room
      add(aft_to_corridor);
      add(rooms_in_order(true));
    } else if (StairForward(k - 1)) {  // arrived at the forward landing
      double sx0, dir;
      stair_x(k - 1, &sx0, &dir);
      const double ax = sx0 + kStairRun + 0.35;
      add({wp(ax, -1.25, z, 0.3), wp(cx1 + 0.6, -1.25, z, 0.4), wp(cx1 + 0.45, 0, z, 0.4),
           wp(cx1 - 0.3, 0, z, 0.45)});
      add(rooms_in_order(false));
      add(corridor_to_aft);
      add(aft_visit());
      if (up) add(aft_to_corridor);
    } else {  // arrived at the aft landing, next to the aft room
      add(aft_visit());
      add(aft_to_corridor);
      add(rooms_in_order(true));
    }
    CorridorFittings(k, corridor[k]);
    for (const SideRoom& r : rooms[k]) HullFittings(out_.scene.compartments[r.compartment], r.side);
    for (int s : {-1, 1}) HullFittings(out_.scene.compartments[aft[k]], s);
    Furnish(land_aft[k], {});
    Furnish(land_fwd[k], {});
    if (up) add(climb());
  }
  out_.scene.Build();
  return std::move(out_);
}

}  // namespace

ShipLayout GenerateShip(const ShipOptions& options, uint64_t seed) {
  ShipOptions o = options;
  o.decks = std::max(o.decks, 2);
  o.length_m = std::max(o.length_m, 18.0);  // room for at least one side room per row
  o.beam_m = std::max(o.beam_m, 8.0);
  Builder b(o, seed);
  return b.Build();
}

}  // namespace hazmap::sim
