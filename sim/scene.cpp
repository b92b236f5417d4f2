#include "sim/scene.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

namespace hazmap::sim {
namespace {

using Eigen::Vector3d;
using Eigen::Vector3f;

constexpr uint32_t kLeafSize = 4;
constexpr double kInf = std::numeric_limits<double>::infinity();

// Slab test of a ray against bounds: entry and exit distances, if they overlap [t0, t1].
bool RayBox(const Vector3d& lo, const Vector3d& hi, const Vector3d& o, const Vector3d& inv_d,
            double t0, double t1, double* t_enter, int* enter_axis) {
  int axis = -1;
  for (int a = 0; a < 3; ++a) {
    double ta = (lo[a] - o[a]) * inv_d[a];
    double tb = (hi[a] - o[a]) * inv_d[a];
    if (std::isnan(ta) || std::isnan(tb)) {  // on a slab plane and parallel to it
      if (o[a] < lo[a] || o[a] > hi[a]) return false;
      continue;
    }
    if (ta > tb) std::swap(ta, tb);
    if (ta > t0) {
      t0 = ta;
      axis = a;
    }
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  *t_enter = t0;
  if (enter_axis) *enter_axis = axis;
  return true;
}

double BoxDistance(const Vector3d& lo, const Vector3d& hi, const Vector3d& p) {
  return (lo - p).cwiseMax(p - hi).cwiseMax(0.0).norm();
}

uint64_t HashCell(int64_t x, int64_t y, int64_t z) {
  uint64_t h = uint64_t(x) * 0x9E3779B97F4A7C15ull ^ uint64_t(y) * 0xC2B2AE3D27D4EB4Full ^
               uint64_t(z) * 0x165667B19E3779F9ull;
  h ^= h >> 29;
  h *= 0xBF58476D1CE4E5B9ull;
  return h ^ (h >> 32);
}

}  // namespace

const std::vector<ClassInfo>& Classes() {
  static const std::vector<ClassInfo> classes = {
      {kBulkhead, "bulkhead", {0.55f, 0.58f, 0.60f}, 0.55f},
      {kDeck, "deck", {0.45f, 0.30f, 0.22f}, 0.45f},
      {kDeckhead, "deckhead", {0.82f, 0.82f, 0.78f}, 0.65f},
      {kDoor, "door", {0.30f, 0.45f, 0.65f}, 0.60f},
      {kHatch, "hatch", {0.85f, 0.70f, 0.15f}, 0.60f},
      {kPipe, "pipe", {0.20f, 0.55f, 0.25f}, 0.50f},
      {kInsulation, "insulation", {0.92f, 0.90f, 0.80f}, 0.80f},
      {kCableTray, "cable_tray", {0.60f, 0.60f, 0.62f}, 0.70f},
      {kValve, "valve", {0.75f, 0.10f, 0.10f}, 0.50f},
      {kTank, "tank", {0.35f, 0.40f, 0.48f}, 0.50f},
      {kLadder, "ladder", {0.80f, 0.65f, 0.10f}, 0.60f},
      {kRailing, "railing", {0.90f, 0.85f, 0.10f}, 0.60f},
      {kMachinery, "machinery", {0.15f, 0.35f, 0.45f}, 0.45f},
      {kElectricalPanel, "electrical_panel", {0.70f, 0.72f, 0.70f}, 0.70f},
      {kLightFixture, "light_fixture", {0.97f, 0.97f, 0.90f}, 0.90f},
      {kVentDuct, "vent_duct", {0.68f, 0.70f, 0.74f}, 0.75f},
      {kHullPlating, "hull_plating", {0.48f, 0.42f, 0.38f}, 0.45f},
      {kStiffener, "stiffener", {0.42f, 0.44f, 0.46f}, 0.50f},
      {kFlange, "gasket_flange", {0.25f, 0.25f, 0.25f}, 0.40f},
      {kCoating, "coating_area", {0.75f, 0.35f, 0.20f}, 0.40f},
      {kWindow, "window", {0.10f, 0.15f, 0.20f}, 0.15f},
      {kOther, "other", {0.50f, 0.45f, 0.55f}, 0.50f},
  };
  return classes;
}

std::optional<Hit> IntersectPrimitive(const Primitive& prim, const Vector3d& o, const Vector3d& d,
                                      double min_m, double max_m) {
  if (prim.shape == Primitive::Shape::kBox) {
    const Vector3d inv = d.cwiseInverse();
    double t;
    int axis;
    if (!RayBox(prim.lo_m, prim.hi_m, o, inv, -kInf, max_m, &t, &axis)) return std::nullopt;
    if (!(t > min_m) || axis < 0) return std::nullopt;
    Hit h;
    h.range_m = t;
    h.normal[axis] = d[axis] > 0 ? -1.0 : 1.0;
    return h;
  }
  const int a = prim.axis, u = (a + 1) % 3, v = (a + 2) % 3;
  const double cu = 0.5 * (prim.lo_m[u] + prim.hi_m[u]), cv = 0.5 * (prim.lo_m[v] + prim.hi_m[v]);
  const double r = 0.5 * (prim.hi_m[u] - prim.lo_m[u]);
  double best = kInf;
  Vector3d normal = Vector3d::Zero();
  const double ou = o[u] - cu, ov = o[v] - cv;
  const double qa = d[u] * d[u] + d[v] * d[v];
  if (qa > 1e-18) {
    const double qb = 2.0 * (d[u] * ou + d[v] * ov);
    const double qc = ou * ou + ov * ov - r * r;
    const double disc = qb * qb - 4.0 * qa * qc;
    if (disc >= 0) {
      const double t = (-qb - std::sqrt(disc)) / (2.0 * qa);
      const double along = o[a] + t * d[a];
      if (t > min_m && t <= max_m && along >= prim.lo_m[a] && along <= prim.hi_m[a]) {
        best = t;
        normal[u] = (ou + t * d[u]) / r;
        normal[v] = (ov + t * d[v]) / r;
      }
    }
  }
  for (int cap = 0; cap < 2; ++cap) {
    const double plane = cap == 0 ? prim.lo_m[a] : prim.hi_m[a];
    if (cap == 0 ? !(d[a] > 0) : !(d[a] < 0)) continue;  // caps are entered from outside only
    const double t = (plane - o[a]) / d[a];
    if (!(t > min_m && t <= max_m && t < best)) continue;
    const double pu = ou + t * d[u], pv = ov + t * d[v];
    if (pu * pu + pv * pv > r * r) continue;
    best = t;
    normal = Vector3d::Zero();
    normal[a] = cap == 0 ? -1.0 : 1.0;
  }
  if (best == kInf) return std::nullopt;
  Hit h;
  h.range_m = best;
  h.normal = normal;
  return h;
}

double SurfaceDistance(const Primitive& prim, const Vector3d& p) {
  if (prim.shape == Primitive::Shape::kBox) {
    const Vector3d below = prim.lo_m - p, above = p - prim.hi_m;
    const Vector3d outside = below.cwiseMax(above);
    if (outside.maxCoeff() > 0) return outside.cwiseMax(0.0).norm();
    return -outside.maxCoeff();  // inside: distance to the nearest face
  }
  const int a = prim.axis, u = (a + 1) % 3, v = (a + 2) % 3;
  const double cu = 0.5 * (prim.lo_m[u] + prim.hi_m[u]), cv = 0.5 * (prim.lo_m[v] + prim.hi_m[v]);
  const double r = 0.5 * (prim.hi_m[u] - prim.lo_m[u]);
  const double dr = std::hypot(p[u] - cu, p[v] - cv) - r;
  const double da = std::max(prim.lo_m[a] - p[a], p[a] - prim.hi_m[a]);
  if (dr <= 0 && da <= 0) return std::min(-dr, -da);
  return std::hypot(std::max(dr, 0.0), std::max(da, 0.0));
}

void Scene::Build() {
  order_.resize(primitives.size());
  for (uint32_t i = 0; i < order_.size(); ++i) order_[i] = i;
  nodes_.clear();
  nodes_.reserve(2 * primitives.size() / kLeafSize + 2);
  if (!primitives.empty()) BuildNode(0, uint32_t(primitives.size()), 0);
}

uint32_t Scene::BuildNode(uint32_t begin, uint32_t end, int depth) {
  const uint32_t index = uint32_t(nodes_.size());
  nodes_.push_back({});
  Vector3d lo = Vector3d::Constant(kInf), hi = -lo, clo = lo, chi = -lo;
  for (uint32_t i = begin; i < end; ++i) {
    const Primitive& p = primitives[order_[i]];
    lo = lo.cwiseMin(p.lo_m);
    hi = hi.cwiseMax(p.hi_m);
    const Vector3d c = 0.5 * (p.lo_m + p.hi_m);
    clo = clo.cwiseMin(c);
    chi = chi.cwiseMax(c);
  }
  nodes_[index].lo = lo;
  nodes_[index].hi = hi;
  if (end - begin <= kLeafSize || depth > 40) {
    nodes_[index].first = begin;
    nodes_[index].count = end - begin;
    return index;
  }
  int axis;
  (chi - clo).maxCoeff(&axis);
  const uint32_t mid = begin + (end - begin) / 2;
  std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                   [&](uint32_t x, uint32_t y) {
                     const double cx = primitives[x].lo_m[axis] + primitives[x].hi_m[axis];
                     const double cy = primitives[y].lo_m[axis] + primitives[y].hi_m[axis];
                     return cx != cy ? cx < cy : x < y;
                   });
  BuildNode(begin, mid, depth + 1);  // the left child is node index + 1
  const uint32_t right = BuildNode(mid, end, depth + 1);
  nodes_[index].right = right;
  return index;
}

std::optional<Hit> Scene::Raycast(const Vector3d& o, const Vector3d& d, double min_m,
                                  double max_m) const {
  if (nodes_.empty()) return std::nullopt;
  const Vector3d inv = d.cwiseInverse();
  std::optional<Hit> best;
  double best_t = max_m;
  std::array<uint32_t, 64> stack;
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const Node& n = nodes_[stack[--top]];
    double t;
    if (!RayBox(n.lo, n.hi, o, inv, min_m, best_t, &t, nullptr)) continue;
    if (n.count > 0) {
      for (uint32_t k = n.first; k < n.first + n.count; ++k) {
        std::optional<Hit> h = IntersectPrimitive(primitives[order_[k]], o, d, min_m, best_t);
        if (h && (h->range_m < best_t || !best)) {
          best_t = h->range_m;
          h->primitive = order_[k];
          best = h;
        }
      }
      continue;
    }
    const uint32_t left = uint32_t(&n - nodes_.data()) + 1;
    // Visit the nearer child first (pushed last).
    double tl = kInf, tr = kInf;
    const bool hl = RayBox(nodes_[left].lo, nodes_[left].hi, o, inv, min_m, best_t, &tl, nullptr);
    const bool hr =
        RayBox(nodes_[n.right].lo, nodes_[n.right].hi, o, inv, min_m, best_t, &tr, nullptr);
    if (hl && hr) {
      stack[top++] = tl < tr ? n.right : left;
      stack[top++] = tl < tr ? left : n.right;
    } else if (hl) {
      stack[top++] = left;
    } else if (hr) {
      stack[top++] = n.right;
    }
  }
  return best;
}

std::optional<Hit> Scene::RaycastBruteForce(const Vector3d& o, const Vector3d& d, double min_m,
                                            double max_m) const {
  std::optional<Hit> best;
  for (uint32_t i = 0; i < primitives.size(); ++i) {
    std::optional<Hit> h = IntersectPrimitive(primitives[i], o, d, min_m, max_m);
    if (h && (!best || h->range_m < best->range_m)) {
      h->primitive = i;
      best = h;
    }
  }
  return best;
}

std::optional<Scene::Nearest> Scene::NearestSurface(const Vector3d& p, double max_m) const {
  if (nodes_.empty()) return std::nullopt;
  std::optional<Nearest> best;
  double best_d = max_m;
  std::array<uint32_t, 64> stack;
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const uint32_t ni = stack[--top];
    const Node& n = nodes_[ni];
    if (BoxDistance(n.lo, n.hi, p) > best_d) continue;
    if (n.count > 0) {
      for (uint32_t k = n.first; k < n.first + n.count; ++k) {
        const Primitive& prim = primitives[order_[k]];
        if (BoxDistance(prim.lo_m, prim.hi_m, p) > best_d) continue;
        const double dist = SurfaceDistance(prim, p);
        if (dist <= best_d) {
          best_d = dist;
          best = Nearest{dist, order_[k]};
        }
      }
      continue;
    }
    const uint32_t left = ni + 1;
    const double dl = BoxDistance(nodes_[left].lo, nodes_[left].hi, p);
    const double dr = BoxDistance(nodes_[n.right].lo, nodes_[n.right].hi, p);
    stack[top++] = dl < dr ? n.right : left;
    stack[top++] = dl < dr ? left : n.right;
  }
  return best;
}

Vector3f Scene::ColorAt(uint32_t i, const Vector3d& p) const {
  const Primitive& prim = primitives[i];
  float f = 1.0f;
  switch (prim.texture) {
    case 1: {  // checker, 0.3 m
      const int64_t s = int64_t(std::floor(p.x() / 0.3)) + int64_t(std::floor(p.y() / 0.3)) +
                        int64_t(std::floor(p.z() / 0.3));
      f = (s & 1) ? 0.78f : 1.0f;
      break;
    }
    case 2: {  // vertical stripes, 0.15 m
      const int64_t s = int64_t(std::floor((p.x() + p.y()) / 0.15));
      f = (s & 1) ? 0.85f : 1.0f;
      break;
    }
    case 3: {  // speckle, 3 cm cells
      const uint64_t h =
          HashCell(int64_t(std::floor(p.x() / 0.03)), int64_t(std::floor(p.y() / 0.03)),
                   int64_t(std::floor(p.z() / 0.03)));
      f = 0.8f + 0.2f * float(h % 1000) / 1000.0f;
      break;
    }
    default:
      break;
  }
  return prim.color * f;
}

int Scene::CompartmentAt(const Vector3d& p) const {
  for (size_t i = 0; i < compartments.size(); ++i) {
    const Compartment& c = compartments[i];
    if ((p.array() >= c.lo_m.array()).all() && (p.array() <= c.hi_m.array()).all()) return int(i);
  }
  return -1;
}

Vector3d Scene::bounds_lo() const { return nodes_.empty() ? Vector3d::Zero() : nodes_[0].lo; }
Vector3d Scene::bounds_hi() const { return nodes_.empty() ? Vector3d::Zero() : nodes_[0].hi; }

}  // namespace hazmap::sim
