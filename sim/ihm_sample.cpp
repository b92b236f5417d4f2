#include "sim/ihm_sample.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>

#include "ingest/ihm_file.h"
#include "storage/files.h"

namespace hazmap::sim {
namespace {

using Eigen::Vector3d;
using nlohmann::json;

const char* const kDeckNames[] = {"tank top", "2nd deck", "main deck", "upper deck", "A deck"};
const std::vector<std::vector<std::string>> kDeckAliases = {{"TT", "inner bottom"},
                                                            {"second deck", "deck 2"},
                                                            {"MD", "deck 3"},
                                                            {"UD", "deck 4"},
                                                            {"deck 5"}};

// "deck1 cargo_hold P1" -> "Cargo hold P1".
std::string DrawingName(const std::string& scene_name) {
  std::string n = scene_name.substr(scene_name.find(' ') + 1);
  std::replace(n.begin(), n.end(), '_', ' ');
  n[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(n[0])));
  return n;
}

struct HazardKind {
  uint16_t class_id;
  const char* part;
  const char* name;
  const char* material;
  const char* parts_where_used;
  const char* status;
};
const HazardKind kKinds[] = {
    {kInsulation, "I-2", "Pipe insulation", "Asbestos", "Lagging of hot pipes", "pchm"},
    {kFlange, "I-2", "Pipe flange gaskets", "Asbestos (chrysotile)", "Gaskets", "contained"},
    {kCableTray, "I-2", "Electric cables on trays", "PCBs", "Cable sheathing", "pchm"},
    {kElectricalPanel, "I-2", "Switchboard", "PCBs", "Capacitors", "contained"},
    {kCoating, "I-1", "Primer paint on bulkhead", "Lead (red lead)", "Primer coat", "contained"},
};

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.0f", v);
  return buf;
}

std::string CsvCell(const std::string& s) {
  if (s.find_first_of(",;\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

}  // namespace

Vector3d WorldToShip(const Vector3d& p) {
  return {p.x() + kAftPerpendicularX_m, p.y(), p.z() + kDoubleBottom_m};
}

Status WriteSampleIhm(const Truth& truth, const std::filesystem::path& dir) {
  const Scene& scene = truth.scene;
  // Decks: each deck index's floor.
  std::map<int, double> floor_z;
  for (const Compartment& c : scene.compartments)
    floor_z[c.deck] = floor_z.count(c.deck) ? std::min(floor_z[c.deck], c.lo_m.z()) : c.lo_m.z();
  if (floor_z.empty() || floor_z.rbegin()->first >= int(std::size(kDeckNames)))
    return InvalidArgument("the scene's decks do not fit the sample IHM's deck names");
  std::vector<ihm::ShipDeck> decks;
  for (const auto& [d, z] : floor_z)
    decks.push_back({kDeckNames[d], kDeckAliases[size_t(d)], z + kDoubleBottom_m});
  HAZMAP_ASSIGN_OR_RETURN(ihm::ShipFrame frame,
                          ihm::ShipFrame::Make(0.0, {{-10, 0.6}, {20, 0.7}}, decks, 3.0));
  ihm::ShipDefinition ship;
  ship.name = "sim-" + truth.preset + "-" + std::to_string(truth.seed);  // the sessions' ship
  ship.frame = frame;
  std::map<std::string, int> name_count;
  for (const Compartment& c : scene.compartments) {
    ihm::ShipCompartment sc;
    sc.name = DrawingName(c.name);
    sc.deck = kDeckNames[c.deck];
    const Vector3d lo = WorldToShip(c.lo_m), hi = WorldToShip(c.hi_m);
    sc.xy_m = {{lo.x(), lo.y()}, {hi.x(), lo.y()}, {hi.x(), hi.y()}, {lo.x(), hi.y()}};
    sc.z_lo_m = lo.z();
    sc.z_hi_m = hi.z();
    ++name_count[sc.name];
    ship.compartments.push_back(sc);
  }
  // Reference marks: inner corners of the engine room (compartment 0).
  {
    const Compartment& er = scene.compartments.front();
    const std::pair<const char*, Vector3d> marks[] = {
        {"ER aft bulkhead / tank top / port corner", {er.lo_m.x(), er.hi_m.y(), er.lo_m.z()}},
        {"ER aft bulkhead / tank top / stbd corner", {er.lo_m.x(), er.lo_m.y(), er.lo_m.z()}},
        {"ER fwd bulkhead / tank top / port corner", {er.hi_m.x(), er.hi_m.y(), er.lo_m.z()}},
        {"ER fwd bulkhead / deckhead / stbd corner", {er.hi_m.x(), er.lo_m.y(), er.hi_m.z()}},
    };
    for (const auto& [name, p] : marks) {
      ihm::ReferencePoint rp;
      rp.name = name;
      rp.ship_m = WorldToShip(p);
      ship.reference_points.push_back(rp);
    }
  }

  // Hazard groups: the primitives of a hazard class in a compartment.
  struct Group {
    int compartment;
    const HazardKind* kind;
    std::vector<uint32_t> instances;
    Vector3d lo = Vector3d::Constant(1e9), hi = Vector3d::Constant(-1e9);
    double area_m2 = 0;
    int count = 0;
  };
  // Each primitive belongs to the compartment holding its middle, or else the nearest within 0.3 m.
  auto home = [&](const Primitive& p) {
    const Vector3d mid = 0.5 * (p.lo_m + p.hi_m);
    int best = -1;
    double best_d = 0.3;
    for (size_t ci = 0; ci < scene.compartments.size(); ++ci) {
      const Compartment& c = scene.compartments[ci];
      const double d = (mid - mid.cwiseMax(c.lo_m).cwiseMin(c.hi_m)).norm();
      if (d < best_d || (d == 0 && best_d > 0)) {
        best = int(ci);
        best_d = d;
      }
    }
    return best;
  };
  std::vector<Group> groups;
  for (const HazardKind& kind : kKinds)
    for (size_t ci = 0; ci < scene.compartments.size(); ++ci) {
      Group g{int(ci), &kind, {}};
      for (const Primitive& p : scene.primitives) {
        if (p.class_id != kind.class_id || home(p) != int(ci)) continue;
        if (std::find(g.instances.begin(), g.instances.end(), p.instance_id) == g.instances.end())
          g.instances.push_back(p.instance_id);
        g.lo = g.lo.cwiseMin(p.lo_m);
        g.hi = g.hi.cwiseMax(p.hi_m);
        const Vector3d e = p.hi_m - p.lo_m;
        g.area_m2 += 2 * (e.x() * e.y() + e.y() * e.z() + e.x() * e.z());
        ++g.count;
      }
      if (g.count > 0) groups.push_back(std::move(g));
    }
  // The hazard the inventory forgot: the engine room's largest group.
  int omitted = -1;
  for (size_t k = 0; k < groups.size(); ++k)
    if (groups[k].compartment == 0 &&
        (omitted < 0 || groups[k].area_m2 > groups[size_t(omitted)].area_m2))
      omitted = int(k);

  std::string csv =
      "Part,No.,Name of equipment and machinery,Location,Materials,Parts where used,"
      "Approximate quantity,Unit,Status,Source document,Page,Remarks\n";
  json truth_rows = json::array();
  int line = 1, number = 0;
  auto add_row = [&](const std::string& part, const std::string& name, const std::string& location,
                     const std::string& material, const std::string& parts, const std::string& qty,
                     const std::string& unit, const std::string& status, const json& row_truth) {
    ++line;
    ++number;
    char no[16];
    std::snprintf(no, sizeof no, "%s.%02d", part.c_str(), number);
    csv += CsvCell(part) + "," + no + "," + CsvCell(name) + "," + CsvCell(location) + "," +
           CsvCell(material) + "," + CsvCell(parts) + "," + qty + "," + unit + "," + status +
           ",IHM Part I rev. 3 (2025)," + std::to_string(10 + number / 8) + ",\n";
    json t = row_truth;
    t["line"] = line;
    t["number"] = no;
    t["location"] = location;
    truth_rows.push_back(t);
  };
  const char* const kFrameStyles[] = {"Fr. %s-%s", "frames %s to %s", "FR%s-%s",
                                      "between frames %s and %s"};
  for (size_t k = 0; k < groups.size(); ++k) {
    const Group& g = groups[k];
    if (int(k) == omitted) continue;
    const Compartment& c = scene.compartments[size_t(g.compartment)];
    const std::string cname = DrawingName(c.name);
    const Vector3d lo = WorldToShip(g.lo), hi = WorldToShip(g.hi);
    const double f0 = std::floor(frame.FrameAt(lo.x())), f1 = std::ceil(frame.FrameAt(hi.x()));
    char frames[64];
    const int style = int(k % std::size(kFrameStyles));
    std::snprintf(frames, sizeof frames, kFrameStyles[style], Num(f0).c_str(), Num(f1).c_str());
    std::string location = cname;
    // The deck when the name alone is ambiguous, and on every other row anyway.
    if (name_count[cname] > 1 || k % 2 == 0) location += ", " + std::string(kDeckNames[c.deck]);
    location += ", " + std::string(frames);
    if (lo.y() > 0.05) location += k % 3 == 0 ? ", PS" : ", port";
    if (hi.y() < -0.05) location += k % 3 == 0 ? ", SB" : ", starboard";
    const bool area = g.kind->class_id == kCoating;
    char qty[32];
    std::snprintf(qty, sizeof qty, area ? "%.1f" : "%.0f",
                  area ? 0.5 * g.area_m2 : double(g.count));
    add_row(g.kind->part, g.kind->name, location, g.kind->material, g.kind->parts_where_used, qty,
            area ? "m2" : "pcs", g.kind->status,
            {{"compartment", c.name},
             {"class", Classes()[g.kind->class_id - 1].name},
             {"instances", g.instances},
             {"frames", {f0, f1}},
             {"lo_world_m", {g.lo.x(), g.lo.y(), g.lo.z()}},
             {"hi_world_m", {g.hi.x(), g.hi.y(), g.hi.z()}},
             {"expect", "observed"}});
  }
  // Listed, but not there: asbestos where the scene has none of its classes.
  for (const Compartment& c : scene.compartments) {
    if (c.kind != "cabin" && c.kind != "mess") continue;
    bool listed = false;
    for (const json& r : truth_rows)
      listed |= r.value("compartment", "") == c.name && r["expect"] == "absent";
    if (listed) continue;
    const std::string location = DrawingName(c.name) + ", " + kDeckNames[c.deck];
    add_row("I-3", c.kind == "cabin" ? "Deckhead lining panels" : "Ceiling panels", location,
            "Asbestos", "Panels", "12", "m2", "pchm",
            {{"compartment", c.name}, {"expect", "absent"}});
    if (std::count_if(truth_rows.begin(), truth_rows.end(),
                      [](const json& r) { return r["expect"] == "absent"; }) == 2)
      break;
  }
  // Gas: the wastes and stores that give off what the sources release.
  if (truth.has_gas)
    for (const GasSource& s : truth.gas.sources) {
      if (s.compartment < 0) continue;
      const Compartment& c = scene.compartments[size_t(s.compartment)];
      const Vector3d p = WorldToShip(s.position_m);
      const double f = std::round(frame.FrameAt(p.x()));
      const std::string location = DrawingName(c.name) + ", " + kDeckNames[c.deck] + ", Fr. " +
                                   Num(f - 2) + "-" + Num(f + 2);
      if (s.species == "CH4")
        add_row("II", "Oily sludge in drip trays", location, "Oily sludge", "", "0.2", "m3",
                "contained", {{"compartment", c.name}, {"species", "CH4"}, {"expect", "gas"}});
      else
        add_row("III-1", "Lead-acid batteries (emergency lighting)", location,
                "Lead-acid batteries", "", "4", "pcs", "contained",
                {{"compartment", c.name}, {"species", s.species}, {"expect", "gas"}});
    }
  // Locations no one can place.
  add_row("I-2", "Gaskets of manhole covers", "Various locations", "Asbestos", "Gaskets", "", "",
          "pchm", {{"expect", "unresolved"}});
  add_row("I-2", "Pump seals", "Pump room, tank top, Fr. 8-10", "Asbestos", "Seals", "6", "pcs",
          "pchm", {{"expect", "unresolved"}});
  add_row("I-2", "Cable penetrations", "Corridor", "PCBs", "Sealing compound", "", "", "pchm",
          {{"expect", "unresolved"}});

  json t;
  t["ship"] = ship.name;
  t["rows"] = truth_rows;
  if (omitted >= 0) {
    const Group& g = groups[size_t(omitted)];
    t["omitted"] = {{"compartment", scene.compartments[size_t(g.compartment)].name},
                    {"class", Classes()[g.kind->class_id - 1].name},
                    {"instances", g.instances},
                    {"lo_world_m", {g.lo.x(), g.lo.y(), g.lo.z()}},
                    {"hi_world_m", {g.hi.x(), g.hi.y(), g.hi.z()}}};
  }
  std::error_code ec;
  std::filesystem::create_directories(dir / kIhmDir, ec);
  if (ec) return Internal("create " + (dir / kIhmDir).string() + ": " + ec.message());
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(dir / kIhmDir / "ship.json",
                                                  ingest::ShipDefinitionJson(ship) + "\n"));
  HAZMAP_RETURN_IF_ERROR(storage::WriteFileAtomic(dir / kIhmDir / "ihm.csv", csv));
  return storage::WriteFileAtomic(dir / kTruthDir / "ihm.json", t.dump(1) + "\n");
}

}  // namespace hazmap::sim
