#include "processing/ihm/ihm_location.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <regex>

#include "processing/core/text_words.h"

namespace hazmap::ihm {
namespace {

void ReplaceAll(std::string& s, std::string_view from, std::string_view to) {
  for (size_t pos = s.find(from); pos != std::string::npos; pos = s.find(from, pos + to.size()))
    s.replace(pos, from.size(), to);
}

// Removes the first whole-words occurrence of `w` (in Words form) from `t`.
bool Take(std::string& t, const std::string& w) {
  const size_t pos = t.find(w);
  if (pos == std::string::npos) return false;
  t.replace(pos, w.size(), " ");
  return true;
}

std::string FrameText(double lo, double hi) {
  auto num = [](double f) {
    char buf[32];
    std::snprintf(buf, sizeof buf, f == std::round(f) ? "%.0f" : "%.1f", f);
    return std::string(buf);
  };
  return lo == hi ? "Fr. " + num(lo) : "Fr. " + num(lo) + "-" + num(hi);
}

}  // namespace

const char* ShipSideName(ShipSide side) {
  switch (side) {
    case ShipSide::kPort:
      return "port";
    case ShipSide::kStarboard:
      return "starboard";
    case ShipSide::kCentre:
      return "centre";
    case ShipSide::kAny:
      break;
  }
  return "";
}

int CompartmentAt(const Eigen::Vector3d& p, const std::vector<ShipCompartment>& compartments) {
  for (size_t k = 0; k < compartments.size(); ++k) {
    const ShipCompartment& c = compartments[k];
    if (p.z() >= c.z_lo_m && p.z() <= c.z_hi_m && PointInPolygon(c.xy_m, p.head<2>()))
      return int(k);
  }
  return -1;
}

ResolvedLocation ResolveLocation(std::string_view text, const ShipFrame& ship,
                                 const std::vector<ShipCompartment>& compartments,
                                 const LocationOptions& options) {
  ResolvedLocation r;
  ParsedLocation& p = r.parsed;
  std::string t;
  for (char c : text) t += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const char* dash : {"\xe2\x80\x93", "\xe2\x80\x94", "\xe2\x88\x92", "\xe2\x80\x92"})
    ReplaceAll(t, dash, "-");

  // Frames first, while digits, dashes and dots still mean something.
  static const std::regex kFrames(
      R"((?:between\s+)?\b(?:frs|fr|frames|frame)(?![a-z])\.?\s*(-?\d+(?:\.\d+)?)(?:\s*(?:-|to|and|\.\.|~)\s*(?:(?:frs|fr|frame)(?![a-z])\.?\s*)?(-?\d+(?:\.\d+)?))?)");
  std::smatch m;
  int frame_mentions = 0;
  std::string rest;
  for (auto it = std::sregex_iterator(t.begin(), t.end(), kFrames); it != std::sregex_iterator();
       ++it)
    ++frame_mentions;
  if (frame_mentions > 1) {
    r.reason = "more than one frame range in '" + std::string(text) + "': write one item per place";
    return r;
  }
  if (std::regex_search(t, m, kFrames)) {
    // from_chars, not stod: a frame of 400 digits is out of range, not an exception.
    double a = 0, b = 0;
    const auto number = [](const std::ssub_match& d, double& out) {
      return std::from_chars(&*d.first, &*d.first + d.length(), out).ec == std::errc();
    };
    if (!number(m[1], a) || !(m[2].matched ? number(m[2], b) : (b = a, true)) ||
        std::abs(a) > 1e6 || std::abs(b) > 1e6) {
      r.reason = "frame number in '" + std::string(text) + "' is out of range";
      return r;
    }
    p.frame_lo = std::min(a, b);
    p.frame_hi = std::max(a, b);
    t = m.prefix().str() + " " + m.suffix().str();
  }
  // Abbreviations written with slashes, before punctuation goes.
  for (auto [from, to] :
       std::initializer_list<std::pair<const char*, const char*>>{{"p/s", " port "},
                                                                  {"s/b", " starboard "},
                                                                  {"c/l", " centre "},
                                                                  {"e/r", " engine room "},
                                                                  {"p&s", " both sides "},
                                                                  {"p+s", " both sides "}})
    ReplaceAll(t, from, to);
  t = Words(t);

  for (const char* w :
       {" throughout the ship ", " throughout the vessel ", " throughout ", " whole ship ",
        " whole vessel ", " entire ship ", " entire vessel ", " all over the ship "})
    if (Take(t, w)) p.whole_ship = true;

  // Deck: the longest name or alias found.
  {
    size_t best_len = 0;
    std::string best_w;
    for (size_t k = 0; k < ship.decks().size(); ++k) {
      std::vector<std::string> names = ship.decks()[k].aliases;
      names.push_back(ship.decks()[k].name);
      for (const std::string& n : names) {
        const std::string w = Words(n);
        if (w.size() > best_len && t.find(w) != std::string::npos) {
          best_len = w.size();
          best_w = w;
          p.deck = int(k);
        }
      }
    }
    if (p.deck >= 0) Take(t, best_w);
  }

  // Compartment: the longest name found; several of that name are told apart
  // by the deck, then by the frames.
  std::vector<int> candidates;
  std::string compartment_words;
  {
    size_t best_len = 0;
    for (size_t k = 0; k < compartments.size(); ++k) {
      const std::string w = Words(compartments[k].name);
      if (w.size() < 3 || t.find(w) == std::string::npos) continue;
      if (w.size() > best_len) {
        best_len = w.size();
        candidates.clear();
        compartment_words = w;
      }
      if (w.size() == best_len) candidates.push_back(int(k));
    }
    if (!candidates.empty()) Take(t, compartment_words);
  }

  for (const char* w : {" port and starboard ", " both sides ", " ps and sb "})
    if (Take(t, w)) p.side = ShipSide::kAny;
  for (const char* w : {" portside ", " port ", " ps "})
    if (Take(t, w)) p.side = ShipSide::kPort;
  for (const char* w : {" starboard ", " stbd ", " stb ", " sb "})
    if (Take(t, w)) p.side = ShipSide::kStarboard;
  for (const char* w : {" centre line ", " center line ", " centreline ", " centerline ",
                        " midships ", " centre ", " center ", " cl "})
    if (Take(t, w)) p.side = ShipSide::kCentre;

  static const char* const kFiller[] = {
      "side",   "sides", "of",    "in",    "at",      "the",           "on",
      "and",    "area",  "areas", "near",  "approx",  "approximately", "no",
      "inside", "from",  "to",    "space", "located", "see",           "ihm"};
  std::vector<std::string> words;
  {
    size_t a = 0;
    while (a < t.size()) {
      while (a < t.size() && t[a] == ' ') ++a;
      size_t b = a;
      while (b < t.size() && t[b] != ' ') ++b;
      if (b > a) {
        const std::string w = t.substr(a, b - a);
        if (std::find(std::begin(kFiller), std::end(kFiller), w) == std::end(kFiller))
          p.unparsed.push_back(w);
      }
      a = b;
    }
  }
  std::string unparsed_text;
  for (const std::string& w : p.unparsed) unparsed_text += (unparsed_text.empty() ? "" : " ") + w;

  // Which of the compartments of that name.
  if (!candidates.empty()) {
    std::vector<int> kept;
    for (int c : candidates)
      if (p.deck < 0 || ship.FindDeck(compartments[size_t(c)].deck) == p.deck) kept.push_back(c);
    if (kept.empty()) {
      r.reason = "'" + compartments[size_t(candidates[0])].name + "' is not on " +
                 ship.decks()[size_t(p.deck)].name + " (it is on " +
                 compartments[size_t(candidates[0])].deck + ")";
      return r;
    }
    if (kept.size() > 1 && p.frame_lo) {
      std::vector<int> overlapping;
      const double x0 = ship.FrameX(*p.frame_lo), x1 = ship.FrameX(*p.frame_hi);
      for (int c : kept) {
        ShipPlace cp;
        cp.xy_m = compartments[size_t(c)].xy_m;
        const AxisAlignedBox b = cp.Bounds();
        if (b.min_m.x() <= x1 && b.max_m.x() >= x0) overlapping.push_back(c);
      }
      if (!overlapping.empty()) kept = overlapping;
    }
    if (kept.size() > 1) {
      std::string decks;
      for (int c : kept) decks += (decks.empty() ? "" : ", ") + compartments[size_t(c)].deck;
      r.reason = "'" + compartments[size_t(kept[0])].name + "' names " +
                 std::to_string(kept.size()) + " compartments (on " + decks +
                 "): add the deck or the frames";
      return r;
    }
    p.compartment = kept[0];
  }

  ShipPlace place;
  if (p.compartment >= 0) {
    const ShipCompartment& c = compartments[size_t(p.compartment)];
    place.xy_m = c.xy_m;
    place.lo_m.z() = c.z_lo_m;
    place.hi_m.z() = c.z_hi_m;
    r.precision = "compartment";
  } else if (p.deck >= 0 || p.frame_lo || p.whole_ship) {
    if (!unparsed_text.empty()) {
      r.reason = "'" + unparsed_text +
                 "' names no compartment of the ship; add it to the ship's compartments or "
                 "correct the location";
      return r;
    }
    if (p.deck >= 0) {
      const auto [lo, hi] = ship.DeckBand(p.deck);
      place.lo_m.z() = lo;
      place.hi_m.z() = hi;
    }
    r.precision = p.frame_lo ? "frames" : p.deck >= 0 ? "deck" : "ship";
  } else {
    r.reason = unparsed_text.empty()
                   ? "the location is empty"
                   : "'" + unparsed_text + "' names no compartment, deck or frame of the ship";
    return r;
  }
  if (p.frame_lo) {
    const double half = *p.frame_lo == *p.frame_hi ? 0.5 : 0.0;
    const double x0 = ship.FrameX(*p.frame_lo - half), x1 = ship.FrameX(*p.frame_hi + half);
    const AxisAlignedBox before = place.Bounds();
    place.lo_m.x() = std::max(place.lo_m.x(), x0);
    place.hi_m.x() = std::min(place.hi_m.x(), x1);
    if (place.Empty()) {
      r.reason = FrameText(*p.frame_lo, *p.frame_hi) + " lies outside " +
                 (p.compartment >= 0 ? "'" + compartments[size_t(p.compartment)].name + "' (" +
                                           FrameText(std::round(ship.FrameAt(before.min_m.x())),
                                                     std::round(ship.FrameAt(before.max_m.x()))) +
                                           ")"
                                     : std::string("the ship"));
      return r;
    }
  }
  if (p.side == ShipSide::kPort) place.lo_m.y() = std::max(place.lo_m.y(), 0.0);
  if (p.side == ShipSide::kStarboard) place.hi_m.y() = std::min(place.hi_m.y(), 0.0);
  if (p.side == ShipSide::kCentre) {
    place.lo_m.y() = std::max(place.lo_m.y(), -options.centre_half_width_m);
    place.hi_m.y() = std::min(place.hi_m.y(), options.centre_half_width_m);
  }
  if (place.Empty()) {
    r.reason = (p.compartment >= 0 ? "'" + compartments[size_t(p.compartment)].name + "'"
                                   : std::string("the place")) +
               " has no " + ShipSideName(p.side) + " side";
    return r;
  }
  if (!unparsed_text.empty()) r.reason = "ignored: '" + unparsed_text + "'";
  r.place = std::move(place);
  return r;
}

std::string DescribeLocation(const Eigen::Vector3d& p, const ShipFrame& ship,
                             const std::vector<ShipCompartment>& compartments,
                             const LocationOptions& options) {
  std::string out;
  const int c = CompartmentAt(p, compartments);
  if (c >= 0) out = compartments[size_t(c)].name;
  const int d = ship.DeckAt(p.z());
  if (d >= 0) out += (out.empty() ? "" : ", ") + ship.decks()[size_t(d)].name;
  const double f = std::round(ship.FrameAt(p.x()));
  out += (out.empty() ? "" : ", ") + FrameText(f, f);
  out += std::abs(p.y()) <= options.centre_half_width_m ? ", centre line"
         : p.y() > 0                                    ? ", port"
                                                        : ", starboard";
  return out;
}

}  // namespace hazmap::ihm
