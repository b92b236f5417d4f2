#include "processing/spatial/delaunay.h"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <string>

namespace hazmap::spatial {
namespace {

__extension__ typedef __int128 Int128;

constexpr uint32_t kGhost = UINT32_MAX;  // the vertex at infinity
constexpr int64_t kMaxCells = int64_t{1} << 26;

// Shewchuk's static error bound for the in-circle determinant evaluated in
// doubles: a result larger than this times the permanent has the right sign.
constexpr double kEps = DBL_EPSILON / 2;
constexpr double kInCircleBound = (10.0 + 96.0 * kEps) * kEps;

struct Grid {
  const std::vector<std::array<int32_t, 2>>& c;
  uint64_t* exact = nullptr;

  int Orient(uint32_t a, uint32_t b, uint32_t p) const {
    // Differences below 2^27, products below 2^54: exact in int64.
    const int64_t abx = int64_t(c[b][0]) - c[a][0], aby = int64_t(c[b][1]) - c[a][1];
    const int64_t apx = int64_t(c[p][0]) - c[a][0], apy = int64_t(c[p][1]) - c[a][1];
    const int64_t det = abx * apy - aby * apx;
    return (det > 0) - (det < 0);
  }

  int InCircle(uint32_t a, uint32_t b, uint32_t cc, uint32_t d) const {
    const double adx = double(c[a][0]) - c[d][0], ady = double(c[a][1]) - c[d][1];
    const double bdx = double(c[b][0]) - c[d][0], bdy = double(c[b][1]) - c[d][1];
    const double cdx = double(c[cc][0]) - c[d][0], cdy = double(c[cc][1]) - c[d][1];
    const double bdxcdy = bdx * cdy, cdxbdy = cdx * bdy, alift = adx * adx + ady * ady;
    const double cdxady = cdx * ady, adxcdy = adx * cdy, blift = bdx * bdx + bdy * bdy;
    const double adxbdy = adx * bdy, bdxady = bdx * ady, clift = cdx * cdx + cdy * cdy;
    const double det =
        alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady);
    const double permanent = (std::abs(bdxcdy) + std::abs(cdxbdy)) * alift +
                             (std::abs(cdxady) + std::abs(adxcdy)) * blift +
                             (std::abs(adxbdy) + std::abs(bdxady)) * clift;
    const double bound = kInCircleBound * permanent;
    if (det > bound) return 1;
    if (-det > bound) return -1;
    if (exact) ++*exact;
    // Differences below 2^27: lifts below 2^55, minors below 2^55, the sum
    // below 2^112.
    const int64_t iax = int64_t(c[a][0]) - c[d][0], iay = int64_t(c[a][1]) - c[d][1];
    const int64_t ibx = int64_t(c[b][0]) - c[d][0], iby = int64_t(c[b][1]) - c[d][1];
    const int64_t icx = int64_t(c[cc][0]) - c[d][0], icy = int64_t(c[cc][1]) - c[d][1];
    const Int128 e = Int128(iax * iax + iay * iay) * (ibx * icy - iby * icx) +
                     Int128(ibx * ibx + iby * iby) * (icx * iay - iax * icy) +
                     Int128(icx * icx + icy * icy) * (iax * iby - ibx * iay);
    return (e > 0) - (e < 0);
  }

  bool Same(uint32_t a, uint32_t b) const { return c[a] == c[b]; }
};

// Index along a Hilbert curve over a 2^16 x 2^16 grid.
uint32_t Hilbert(uint32_t x, uint32_t y) {
  uint32_t d = 0;
  for (uint32_t s = 1u << 15; s > 0; s >>= 1) {
    const uint32_t rx = (x & s) ? 1 : 0, ry = (y & s) ? 1 : 0;
    d += s * s * ((3 * rx) ^ ry);
    if (ry == 0) {
      if (rx == 1) {
        x = s - 1 - x;
        y = s - 1 - y;
      }
      std::swap(x, y);
    }
  }
  return d;
}

// Triangles with vertex and neighbour links; a ghost triangle keeps the
// vertex at infinity in v[2], so v[0] -> v[1] is a hull edge seen from outside.
struct Tri {
  uint32_t v[3];
  uint32_t n[3];  // n[i]: across the edge opposite v[i]
};

class BowyerWatson {
 public:
  BowyerWatson(const Grid& grid, size_t n) : g_(grid), mark_(), start_of_(n + 1, 0) {
    tris_.reserve(2 * n + 8);
    mark_.reserve(2 * n + 8);
  }

  void Start(uint32_t a, uint32_t b, uint32_t c) {
    tris_ = {{{a, b, c}, {1, 2, 3}},
             {{c, b, kGhost}, {3, 2, 0}},
             {{a, c, kGhost}, {1, 3, 0}},
             {{b, a, kGhost}, {2, 1, 0}}};
    mark_.assign(4, 0);
    last_ = 0;
  }

  // Inserts p; returns p, or the earlier vertex at p's place.
  uint32_t Insert(uint32_t p) {
    uint32_t t = Locate(p);
    if (!Ghost(t))
      for (uint32_t v : tris_[t].v)
        if (g_.Same(v, p)) return v;
    Cavity(t, p);
    Fill(p);
    return p;
  }

  const std::vector<Tri>& triangles() const { return tris_; }
  static bool Ghost(const Tri& t) { return t.v[2] == kGhost; }

 private:
  bool Ghost(uint32_t t) const { return Ghost(tris_[t]); }

  // Visibility walk from the last new triangle to one that holds p, or to a
  // ghost whose hull edge p lies beyond.
  uint32_t Locate(uint32_t p) {
    uint32_t t = last_;
    for (;;) {
      const Tri& T = tris_[t];
      rng_ = rng_ * 1103515245u + 12345u;
      const uint32_t first = rng_ >> 16;
      bool moved = false;
      for (int k = 0; k < 3; ++k) {
        const uint32_t e = (first + uint32_t(k)) % 3;
        if (g_.Orient(T.v[(e + 1) % 3], T.v[(e + 2) % 3], p) < 0) {
          t = T.n[e];
          moved = true;
          break;
        }
      }
      if (!moved || Ghost(t)) return t;
    }
  }

  // Whether p lies in the open circumcircle of t; for a ghost, in the open
  // half-plane beyond its hull edge or on the edge's open segment.
  bool Conflict(uint32_t t, uint32_t p) const {
    const Tri& T = tris_[t];
    if (!Ghost(T)) return g_.InCircle(T.v[0], T.v[1], T.v[2], p) > 0;
    const int o = g_.Orient(T.v[0], T.v[1], p);
    if (o != 0) return o > 0;
    const auto& c = g_.c;
    const int64_t abx = int64_t(c[T.v[1]][0]) - c[T.v[0]][0],
                  aby = int64_t(c[T.v[1]][1]) - c[T.v[0]][1];
    const int64_t apx = int64_t(c[p][0]) - c[T.v[0]][0], apy = int64_t(c[p][1]) - c[T.v[0]][1];
    const int64_t along = abx * apx + aby * apy;
    return along > 0 && along < abx * abx + aby * aby;
  }

  // The triangles in conflict with p, found from t (which is), and the edges
  // around them.
  void Cavity(uint32_t t, uint32_t p) {
    stamp_ += 2;
    cavity_.clear();
    boundary_.clear();
    stack_.assign(1, t);
    mark_[t] = stamp_;
    while (!stack_.empty()) {
      const uint32_t c = stack_.back();
      stack_.pop_back();
      cavity_.push_back(c);
      for (int e = 0; e < 3; ++e) {
        const uint32_t nb = tris_[c].n[e];
        if (mark_[nb] == stamp_) continue;  // in the cavity: an inner edge
        if (mark_[nb] != stamp_ + 1) {
          if (Conflict(nb, p)) {
            mark_[nb] = stamp_;
            stack_.push_back(nb);
            continue;
          }
          mark_[nb] = stamp_ + 1;
        }
        boundary_.push_back({tris_[c].v[(e + 1) % 3], tris_[c].v[(e + 2) % 3], nb});
      }
    }
  }

  // One new triangle (u, v, p) per cavity edge, in the cavity's slots first.
  void Fill(uint32_t p) {
    const size_t n = boundary_.size();
    slots_.resize(n);
    for (size_t k = 0; k < n; ++k) {
      if (k < cavity_.size()) {
        slots_[k] = cavity_[k];
      } else {
        slots_[k] = uint32_t(tris_.size());
        tris_.push_back({});
        mark_.push_back(0);
      }
      start_of_[Slot(boundary_[k].u)] = uint32_t(k);
    }
    for (size_t k = 0; k < n; ++k) {
      const Edge& b = boundary_[k];
      Tri& T = tris_[slots_[k]];
      T.v[0] = b.u;
      T.v[1] = b.v;
      T.v[2] = p;
      T.n[2] = b.outer;
      T.n[0] = slots_[start_of_[Slot(b.v)]];
      Tri& O = tris_[b.outer];
      for (int j = 0; j < 3; ++j)
        if (O.v[j] != b.u && O.v[j] != b.v) O.n[j] = slots_[k];
    }
    for (size_t k = 0; k < n; ++k) tris_[tris_[slots_[k]].n[0]].n[1] = slots_[k];
    for (size_t k = 0; k < n; ++k) {
      Tri& T = tris_[slots_[k]];
      // Keep the vertex at infinity last: (g, v, p) -> (v, p, g), (u, g, p) -> (p, u, g).
      if (T.v[0] == kGhost) {
        T = {{T.v[1], T.v[2], T.v[0]}, {T.n[1], T.n[2], T.n[0]}};
      } else if (T.v[1] == kGhost) {
        T = {{T.v[2], T.v[0], T.v[1]}, {T.n[2], T.n[0], T.n[1]}};
      } else {
        last_ = slots_[k];
      }
    }
  }

  size_t Slot(uint32_t v) const { return v == kGhost ? start_of_.size() - 1 : v; }

  struct Edge {
    uint32_t u, v, outer;
  };
  const Grid& g_;
  std::vector<Tri> tris_;
  std::vector<uint32_t> mark_;
  uint32_t stamp_ = 0;
  std::vector<uint32_t> start_of_;  // vertex -> boundary edge starting there
  std::vector<uint32_t> cavity_, stack_, slots_;
  std::vector<Edge> boundary_;
  uint32_t last_ = 0;
  uint32_t rng_ = 1;
};

}  // namespace

Status DelaunayOptions::Validate() const {
  const DelaunayOptions& options = *this;
  if (!(options.resolution > 0) || !std::isfinite(options.resolution))
    return InvalidArgument("delaunay: resolution must be a positive number");
  return Status::Ok();
}

Result<Triangulation> Delaunay(std::span<const Eigen::Vector2d> points,
                               const DelaunayOptions& options, const Interrupter& interrupter) {
  HAZMAP_RETURN_IF_ERROR(options.Validate());
  if (points.size() >= (size_t{1} << 31))
    return InvalidArgument("delaunay: " + std::to_string(points.size()) +
                           " points are more than 2^31");
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(INFINITY), hi = -lo;
  for (size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite())
      return InvalidArgument("delaunay: point " + std::to_string(i) + " is not finite");
    lo = lo.cwiseMin(points[i]);
    hi = hi.cwiseMax(points[i]);
  }
  Triangulation out;
  out.resolution = options.resolution;
  out.origin = points.empty() ? Eigen::Vector2d::Zero() : lo;
  const Eigen::Vector2d span_cells = (hi - lo) / options.resolution;
  if (!points.empty() && span_cells.maxCoeff() >= double(kMaxCells - 1))
    return InvalidArgument("delaunay: the points span " + std::to_string((hi - lo).maxCoeff()) +
                           " units, over 2^26 cells of " + std::to_string(options.resolution) +
                           "; use a coarser resolution");
  const size_t n = points.size();
  out.cells.resize(n);
  out.points.resize(n);
  for (size_t i = 0; i < n; ++i) {
    for (int a = 0; a < 2; ++a)
      out.cells[i][a] = int32_t(std::llround((points[i][a] - lo[a]) / options.resolution));
    out.points[i] = lo + options.resolution * Eigen::Vector2d(out.cells[i][0], out.cells[i][1]);
  }

  // Hilbert order: consecutive insertions are neighbours, so walks are short.
  std::vector<uint64_t> order(n);
  const double scale = 65535.0 / std::max(1.0, span_cells.maxCoeff());
  for (size_t i = 0; i < n; ++i)
    order[i] =
        uint64_t(Hilbert(uint32_t(out.cells[i][0] * scale), uint32_t(out.cells[i][1] * scale)))
            << 32 |
        i;
  std::sort(order.begin(), order.end());
  for (uint64_t& o : order) o &= 0xFFFFFFFFu;

  Grid grid{out.cells, &out.exact_incircle};
  // The first three distinct, non-collinear points in that order.
  size_t i1 = 1, i2 = 0;
  while (i1 < n && grid.Same(uint32_t(order[0]), uint32_t(order[i1]))) ++i1;
  for (size_t k = i1 + 1; k < n && i2 == 0; ++k)
    if (grid.Orient(uint32_t(order[0]), uint32_t(order[i1]), uint32_t(order[k])) != 0) i2 = k;
  if (i1 >= n || i2 == 0)
    return InvalidArgument("delaunay: " + std::to_string(n) +
                           " points do not span a plane (fewer than 3 distinct, or all collinear)");
  uint32_t a = uint32_t(order[0]), b = uint32_t(order[i1]), c = uint32_t(order[i2]);
  if (grid.Orient(a, b, c) < 0) std::swap(b, c);
  BowyerWatson bw(grid, n);
  bw.Start(a, b, c);
  out.vertex_of.assign(n, 0);
  out.vertex_of[a] = a;
  out.vertex_of[b] = b;
  out.vertex_of[c] = c;
  for (size_t k = 1; k < n; ++k) {
    if (k == i1 || k == i2) continue;
    if ((k & 0xFFFF) == 0) {
      if (interrupter.cancelled()) return Cancelled("delaunay cancelled");
      interrupter.progress(double(k) / double(n), "triangulating");
    }
    const uint32_t p = uint32_t(order[k]);
    out.vertex_of[p] = bw.Insert(p);
    out.duplicates += out.vertex_of[p] != p;
  }

  const std::vector<Tri>& tris = bw.triangles();
  std::vector<int32_t> index(tris.size(), Triangulation::kHull);
  for (size_t t = 0; t < tris.size(); ++t)
    if (!BowyerWatson::Ghost(tris[t])) {
      index[t] = int32_t(out.triangles.size());
      out.triangles.push_back({tris[t].v[0], tris[t].v[1], tris[t].v[2]});
    }
  out.neighbours.resize(out.triangles.size());
  for (size_t t = 0; t < tris.size(); ++t)
    if (index[t] != Triangulation::kHull)
      for (int e = 0; e < 3; ++e) out.neighbours[size_t(index[t])][e] = index[tris[t].n[e]];
  return out;
}

int Orientation(const Triangulation& t, uint32_t a, uint32_t b, uint32_t c) {
  return Grid{t.cells}.Orient(a, b, c);
}

int InCircle(const Triangulation& t, uint32_t a, uint32_t b, uint32_t c, uint32_t d) {
  return Grid{t.cells}.InCircle(a, b, c, d);
}

DelaunayCheck CheckDelaunay(const Triangulation& t) {
  DelaunayCheck out;
  const Grid grid{t.cells};
  std::vector<uint8_t> used(t.points.size(), 0);
  for (const auto& v : t.triangles)
    for (uint32_t i : v) used[i] = 1;
  for (uint32_t i = 0; i < t.points.size(); ++i)
    out.missing_points += t.vertex_of.size() == t.points.size() && t.vertex_of[i] == i && !used[i];
  for (size_t i = 0; i < t.triangles.size(); ++i) {
    const auto& v = t.triangles[i];
    if (grid.Orient(v[0], v[1], v[2]) <= 0) ++out.bad_triangles;
    for (int e = 0; e < 3; ++e) {
      const int32_t nb = t.neighbours[i][e];
      if (nb == Triangulation::kHull) continue;
      const auto& w = t.triangles[size_t(nb)];
      int back = -1;
      for (int j = 0; j < 3; ++j)
        if (t.neighbours[size_t(nb)][j] == int32_t(i)) back = j;
      if (back < 0) {
        ++out.bad_triangles;
        continue;
      }
      if (grid.InCircle(v[0], v[1], v[2], w[back]) > 0) ++out.empty_circle_violations;
    }
  }
  return out;
}

}  // namespace hazmap::spatial
