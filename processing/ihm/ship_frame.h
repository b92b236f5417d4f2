// The ship's own frame, as its drawings and its IHM speak of places: x forward
// from the aft perpendicular, y to port, z up from the baseline; frame numbers
// along x, named decks along z, named compartments as prisms. And the
// registration of a session's map frame to it.
#pragma once

#include <Eigen/Geometry>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "processing/core/region.h"
#include "processing/core/status.h"

namespace hazmap::ihm {

// From `first_frame` on (until the next row's), frames are `spacing_m` apart.
struct FrameSpacing {
  int first_frame = 0;
  double spacing_m = 0.6;
};

// A deck: the surface people stand on, at z_m above the baseline. Its space
// reaches up to the next deck's surface.
struct ShipDeck {
  std::string name;                  // as the drawings write it: "tank top", "2nd deck"
  std::vector<std::string> aliases;  // other spellings: "TT", "second deck"
  double z_m = 0;
};

// A named space as a vertical prism in the ship frame.
struct ShipCompartment {
  int64_t id = 0;  // catalog id (0 before it is stored)
  std::string name;
  std::string deck;                   // the deck it stands on (a ShipDeck name)
  std::vector<Eigen::Vector2d> xy_m;  // outline, >= 3 corners, either orientation
  double z_lo_m = 0, z_hi_m = 0;
  std::string source = "drawing";  // drawing | planning (named from a deck's segmentation)
};

constexpr double kUnbounded = std::numeric_limits<double>::infinity();

// A place in the ship frame: an optional outline, within box limits.
struct ShipPlace {
  std::vector<Eigen::Vector2d> xy_m;  // empty: no outline
  Eigen::Vector3d lo_m = Eigen::Vector3d::Constant(-kUnbounded);
  Eigen::Vector3d hi_m = Eigen::Vector3d::Constant(kUnbounded);
  // p within margin_m of the place across (the outline's test is exact
  // inside and within margin_m of an edge) and in z; with margin_z_m >= 0, z
  // may be that far above the top instead (fittings hang from a deckhead into
  // its plating) and not below the bottom (nothing stands under a floor).
  bool Contains(const Eigen::Vector3d& p_ship_m, double margin_m = 0, double margin_z_m = -1) const;
  // The bounded box of the place (the outline's box within the limits).
  AxisAlignedBox Bounds() const;
  bool Empty() const;  // a limit excludes everything
};

bool PointInPolygon(const std::vector<Eigen::Vector2d>& polygon, const Eigen::Vector2d& p);
// Distance from p to the polygon: 0 inside, else to its nearest edge.
double OutlineDistance(const std::vector<Eigen::Vector2d>& polygon, const Eigen::Vector2d& p);

class ShipFrame {
 public:
  // Frame 0 sits at x = frame0_x_m (0 when frame 0 is at the aft perpendicular).
  // `spacing` is sorted by first_frame; frames below the first row take its
  // spacing. Decks are sorted by height. INVALID_ARGUMENT names a bad row.
  static Result<ShipFrame> Make(double frame0_x_m, std::vector<FrameSpacing> spacing,
                                std::vector<ShipDeck> decks, double top_deck_height_m = 3.0);
  ShipFrame() = default;

  double FrameX(double frame) const;  // x of a (fractional) frame number
  double FrameAt(double x_m) const;   // the inverse
  const std::vector<ShipDeck>& decks() const { return decks_; }
  const std::vector<FrameSpacing>& spacing() const { return spacing_; }
  double frame0_x_m() const { return frame0_x_m_; }
  double top_deck_height_m() const { return top_deck_height_m_; }
  // Index of the deck named (or aliased, case and spaces ignored) `name`, or -1.
  int FindDeck(std::string_view name) const;
  // [z of the deck, z of the next deck up).
  std::pair<double, double> DeckBand(int deck) const;
  // Index of the deck whose band holds z, or -1 below the lowest.
  int DeckAt(double z_m) const;

 private:
  double frame0_x_m_ = 0;
  std::vector<FrameSpacing> spacing_{FrameSpacing{}};
  std::vector<ShipDeck> decks_;
  double top_deck_height_m_ = 3.0;
};

// A point known both in a session's map (picked there) and on the drawings.
struct ReferencePoint {
  std::string name;
  Eigen::Vector3d map_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d ship_m = Eigen::Vector3d::Zero();
};

// A ship as its drawings define it.
struct ShipDefinition {
  std::string name;
  ShipFrame frame;
  std::vector<ShipCompartment> compartments;
  std::vector<ReferencePoint> reference_points;  // marks on the drawings (ship_m only)
};

struct PointRegistrationOptions {
  double max_rms_m = 0.10;    // picked points and drawings agree this well, or it fails
  double min_spread_m = 1.0;  // the points span at least this in two directions
};

struct Registration {
  Eigen::Isometry3d T_ship_map = Eigen::Isometry3d::Identity();
  double rms_m = 0, max_m = 0;
  std::vector<double> residuals_m;  // per reference point, ship frame
};

// Rigid (no scale) least squares, Umeyama's closed form. INVALID_ARGUMENT for
// fewer than 3 points, points in a line, or a fit worse than max_rms_m (naming
// the worst point).
Result<Registration> RegisterByPoints(const std::vector<ReferencePoint>& points,
                                      const PointRegistrationOptions& options = {});

}  // namespace hazmap::ihm
