#include "processing/ihm/ship_frame.h"

#include "processing/core/text_words.h"

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>

namespace hazmap::ihm {
namespace {

double SegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                       const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

std::string Fixed(double v, int digits = 3) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

}  // namespace

bool PointInPolygon(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& p) {
  bool inside = false;
  for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const Eigen::Vector2d &a = poly[i], &b = poly[j];
    if ((a.y() > p.y()) != (b.y() > p.y()) &&
        p.x() < (b.x() - a.x()) * (p.y() - a.y()) / (b.y() - a.y()) + a.x())
      inside = !inside;
  }
  return inside;
}

double OutlineDistance(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& p) {
  if (PointInPolygon(poly, p)) return 0;
  double d = INFINITY;
  for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++)
    d = std::min(d, SegmentDistance(p, poly[j], poly[i]));
  return d;
}

bool ShipPlace::Contains(const Eigen::Vector3d& p, double margin_m, double margin_z_m) const {
  for (int k = 0; k < 3; ++k) {
    const bool z = k == 2 && margin_z_m >= 0;
    if (p[k] < lo_m[k] - (z ? 0.0 : margin_m) || p[k] > hi_m[k] + (z ? margin_z_m : margin_m))
      return false;
  }
  if (xy_m.size() < 3) return true;
  const double d = OutlineDistance(xy_m, p.head<2>());
  return d == 0 || d <= margin_m;
}

AxisAlignedBox ShipPlace::Bounds() const {
  AxisAlignedBox b{lo_m, hi_m};
  if (xy_m.size() >= 3) {
    Eigen::Vector2d lo = xy_m[0], hi = xy_m[0];
    for (const Eigen::Vector2d& v : xy_m) {
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
    b.min_m.head<2>() = b.min_m.head<2>().cwiseMax(lo);
    b.max_m.head<2>() = b.max_m.head<2>().cwiseMin(hi);
  }
  return b;
}

bool ShipPlace::Empty() const {
  const AxisAlignedBox b = Bounds();
  return (b.max_m.array() < b.min_m.array()).any();
}

Result<ShipFrame> ShipFrame::Make(double frame0_x_m, std::vector<FrameSpacing> spacing,
                                  std::vector<ShipDeck> decks, double top_deck_height_m) {
  if (!std::isfinite(frame0_x_m)) return InvalidArgument("frame 0's x is not finite");
  if (spacing.empty()) return InvalidArgument("the frame spacing table is empty");
  std::sort(spacing.begin(), spacing.end(), [](const FrameSpacing& a, const FrameSpacing& b) {
    return a.first_frame < b.first_frame;
  });
  for (size_t k = 0; k < spacing.size(); ++k) {
    if (!(spacing[k].spacing_m > 0.05 && spacing[k].spacing_m < 10))
      return InvalidArgument("frame spacing from frame " + std::to_string(spacing[k].first_frame) +
                             " is " + Fixed(spacing[k].spacing_m) +
                             " m; frame spacings are between 0.05 and 10 m");
    if (k > 0 && spacing[k].first_frame == spacing[k - 1].first_frame)
      return InvalidArgument("frame " + std::to_string(spacing[k].first_frame) +
                             " starts two rows of the frame spacing table");
  }
  std::sort(decks.begin(), decks.end(),
            [](const ShipDeck& a, const ShipDeck& b) { return a.z_m < b.z_m; });
  for (size_t k = 0; k < decks.size(); ++k) {
    if (Squash(decks[k].name).empty()) return InvalidArgument("a deck has no name");
    if (!std::isfinite(decks[k].z_m))
      return InvalidArgument("deck '" + decks[k].name + "' has no finite height");
    for (size_t j = 0; j < k; ++j) {
      if (decks[j].z_m == decks[k].z_m)
        return InvalidArgument("decks '" + decks[j].name + "' and '" + decks[k].name +
                               "' are at the same height");
      std::vector<std::string> a = decks[j].aliases, b = decks[k].aliases;
      a.push_back(decks[j].name);
      b.push_back(decks[k].name);
      for (const std::string& x : a)
        for (const std::string& y : b)
          if (Squash(x) == Squash(y))
            return InvalidArgument("decks '" + decks[j].name + "' and '" + decks[k].name +
                                   "' share the name '" + y + "'");
    }
  }
  if (!(top_deck_height_m > 0)) return InvalidArgument("the top deck's height must be positive");
  ShipFrame f;
  f.frame0_x_m_ = frame0_x_m;
  f.spacing_ = std::move(spacing);
  f.decks_ = std::move(decks);
  f.top_deck_height_m_ = top_deck_height_m;
  return f;
}

double ShipFrame::FrameX(double frame) const {
  // x(f) = x(0) + the integral of the spacing from frame 0 to f; row k's
  // spacing holds over [first_frame(k), first_frame(k+1)), the first row's also below.
  auto integral = [&](double a, double b) {
    double sum = 0;
    for (size_t k = 0; k < spacing_.size(); ++k) {
      const double lo = k == 0 ? -kUnbounded : spacing_[k].first_frame;
      const double hi = k + 1 < spacing_.size() ? spacing_[k + 1].first_frame : kUnbounded;
      sum += std::max(0.0, std::min(b, hi) - std::max(a, lo)) * spacing_[k].spacing_m;
    }
    return sum;
  };
  return frame >= 0 ? frame0_x_m_ + integral(0, frame) : frame0_x_m_ - integral(frame, 0);
}

double ShipFrame::FrameAt(double x_m) const {
  size_t k = 0;
  while (k + 1 < spacing_.size() && FrameX(spacing_[k + 1].first_frame) <= x_m) ++k;
  return spacing_[k].first_frame + (x_m - FrameX(spacing_[k].first_frame)) / spacing_[k].spacing_m;
}

int ShipFrame::FindDeck(std::string_view name) const {
  const std::string key = Squash(name);
  if (key.empty()) return -1;
  for (size_t k = 0; k < decks_.size(); ++k) {
    if (Squash(decks_[k].name) == key) return int(k);
    for (const std::string& a : decks_[k].aliases)
      if (Squash(a) == key) return int(k);
  }
  return -1;
}

std::pair<double, double> ShipFrame::DeckBand(int deck) const {
  const double lo = decks_[size_t(deck)].z_m;
  const double hi =
      size_t(deck) + 1 < decks_.size() ? decks_[size_t(deck) + 1].z_m : lo + top_deck_height_m_;
  return {lo, hi};
}

int ShipFrame::DeckAt(double z_m) const {
  int found = -1;
  for (size_t k = 0; k < decks_.size(); ++k)
    if (z_m >= decks_[k].z_m) found = int(k);
  return found;
}

Result<Registration> RegisterByPoints(const std::vector<ReferencePoint>& points,
                                      const PointRegistrationOptions& options) {
  if (points.size() < 3)
    return InvalidArgument("registration needs 3 or more reference points, got " +
                           std::to_string(points.size()));
  const int n = int(points.size());
  Eigen::Matrix3Xd map(3, n), ship(3, n);
  for (int i = 0; i < n; ++i) {
    if (!points[size_t(i)].map_m.allFinite() || !points[size_t(i)].ship_m.allFinite())
      return InvalidArgument("reference point '" + points[size_t(i)].name + "' is not finite");
    map.col(i) = points[size_t(i)].map_m;
    ship.col(i) = points[size_t(i)].ship_m;
  }
  // Two directions of spread in both sets, else the rotation about their line is free.
  for (const Eigen::Matrix3Xd* m : {&map, &ship}) {
    const Eigen::Matrix3Xd c = m->colwise() - m->rowwise().mean();
    Eigen::JacobiSVD<Eigen::Matrix3Xd> svd(c);
    const double second = svd.singularValues()[1] / std::sqrt(double(n));
    if (second < 0.5 * options.min_spread_m)
      return InvalidArgument("the reference points lie (nearly) in a line (" + Fixed(second, 2) +
                             " m across it); pick at least one well off the line of the others");
  }
  const Eigen::Matrix4d T = Eigen::umeyama(map, ship, false);
  Registration r;
  r.T_ship_map.matrix() = T;
  double sum2 = 0;
  size_t worst = 0;
  for (int i = 0; i < n; ++i) {
    const double e = (r.T_ship_map * map.col(i) - ship.col(i)).norm();
    r.residuals_m.push_back(e);
    sum2 += e * e;
    if (e > r.residuals_m[worst]) worst = size_t(i);
  }
  r.rms_m = std::sqrt(sum2 / n);
  r.max_m = r.residuals_m[worst];
  if (r.rms_m > options.max_rms_m)
    return InvalidArgument("reference points do not fit a rigid motion: RMS " + Fixed(r.rms_m) +
                           " m > " + Fixed(options.max_rms_m) + " m; '" + points[worst].name +
                           "' is worst at " + Fixed(r.max_m) +
                           " m: check its map and ship coordinates");
  return r;
}

}  // namespace hazmap::ihm
