#include "clients/cli/ihm_commands.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "clients/cli/output.h"
#include "clients/cli/proto_output.h"
#include "ingest/ihm_file.h"
#include "pipeline/map_render.h"
#include "sim/ihm_sample.h"
#include "sim/truth.h"

namespace hazmap::cli {

namespace pb = hazmap::v1;
namespace fs = std::filesystem;

struct IhmCommands {
  CLI::App* ihm = nullptr;
  CLI::App* ship = nullptr;
  CLI::App* reg = nullptr;
  CLI::App* name = nullptr;
  CLI::App* import = nullptr;
  CLI::App* unresolved = nullptr;
  CLI::App* link = nullptr;
  CLI::App* query = nullptr;
  CLI::App* report = nullptr;
  CLI::App* sample = nullptr;
  std::string file, ship_name, session_id, reference_session, format, document_name;
  std::string compartment, deck, out, map_dir, note, instance, hotspot;
  std::vector<std::string> materials, classes;
  std::vector<double> frames, region;
  bool skip_bad_rows = false, rules = false;
  double max_rms_m = 0, floor_z_m = 0;
  uint32_t compartment_id = 0;
  int64_t item_id = 0, compartment_link = 0, reject = 0, restore = 0;
};

namespace {

Result<std::string> ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound("cannot read " + path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string Fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

pb::Ship ToProto(const ihm::ShipDefinition& d) {
  pb::Ship s;
  s.set_name(d.name);
  s.set_frame0_x_m(d.frame.frame0_x_m());
  s.set_top_deck_height_m(d.frame.top_deck_height_m());
  for (const ihm::FrameSpacing& f : d.frame.spacing()) {
    pb::FrameSpacing* o = s.add_frame_spacing();
    o->set_from_frame(f.first_frame);
    o->set_spacing_m(f.spacing_m);
  }
  for (const ihm::ShipDeck& k : d.frame.decks()) {
    pb::Deck* o = s.add_decks();
    o->set_name(k.name);
    for (const std::string& a : k.aliases) o->add_aliases(a);
    o->set_z_m(k.z_m);
  }
  for (const ihm::ShipCompartment& c : d.compartments) {
    pb::ShipCompartment* o = s.add_compartments();
    o->set_name(c.name);
    o->set_deck(c.deck);
    for (const Eigen::Vector2d& v : c.xy_m) {
      pb::Vec2* p = o->add_outline_m();
      p->set_x(v.x());
      p->set_y(v.y());
    }
    o->set_z_lo_m(c.z_lo_m);
    o->set_z_hi_m(c.z_hi_m);
  }
  for (const ihm::ReferencePoint& p : d.reference_points) {
    pb::ReferencePoint* o = s.add_reference_points();
    o->set_name(p.name);
    o->mutable_ship_m()->set_x(p.ship_m.x());
    o->mutable_ship_m()->set_y(p.ship_m.y());
    o->mutable_ship_m()->set_z(p.ship_m.z());
  }
  return s;
}

// name,map_x,map_y,map_z[,ship_x,ship_y,ship_z] per line; '#' comments.
Result<std::vector<pb::ReferencePoint>> ReadPoints(const std::string& path) {
  HAZMAP_ASSIGN_OR_RETURN(std::string text, ReadText(path));
  std::vector<pb::ReferencePoint> out;
  std::istringstream in(text);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> f;
    std::stringstream ls(line);
    std::string cell;
    while (std::getline(ls, cell, ',')) f.push_back(cell);
    if (f.size() != 4 && f.size() != 7)
      return InvalidArgument(path + " line " + std::to_string(n) +
                             ": name,map_x,map_y,map_z[,ship_x,ship_y,ship_z]");
    pb::ReferencePoint p;
    p.set_name(f[0]);
    try {
      p.mutable_map_m()->set_x(std::stod(f[1]));
      p.mutable_map_m()->set_y(std::stod(f[2]));
      p.mutable_map_m()->set_z(std::stod(f[3]));
      if (f.size() == 7) {
        p.mutable_ship_m()->set_x(std::stod(f[4]));
        p.mutable_ship_m()->set_y(std::stod(f[5]));
        p.mutable_ship_m()->set_z(std::stod(f[6]));
      }
    } catch (const std::exception&) {
      return InvalidArgument(path + " line " + std::to_string(n) +
                             ": a coordinate is not a number");
    }
    out.push_back(p);
  }
  return out;
}

std::string PlaceText(const pb::ItemLocation& l) {
  if (!l.resolved()) return "unresolved: " + l.reason();
  std::string s = l.compartment().empty() ? l.precision() : l.compartment();
  if (!l.deck().empty() && l.compartment().empty()) s += ", " + l.deck();
  if (l.has_frames()) s += Fmt(", Fr. %.0f", l.frame_lo()) + Fmt("-%.0f", l.frame_hi());
  if (!l.side().empty()) s += ", " + l.side();
  return s;
}

std::string ObservationText(const pb::Observation& o) {
  if (o.kind() == "hotspot")
    return o.species() + " hotspot (peak " + Fmt("%.1f", o.peak_value()) + ") at " + o.where();
  return o.class_name() + " #" + std::to_string(o.instance()) + " (" + std::to_string(o.points()) +
         " pts, conf " + Fmt("%.2f", o.confidence()) + ") at " + o.where();
}

std::string EvidenceText(const pb::HazardItem& h) {
  if (h.evidence_size() == 0)
    return !h.location().resolved() ? "-" : h.scanned() ? "none (scanned)" : "none (not scanned)";
  std::string s;
  for (const pb::Observation& o : h.evidence()) s += (s.empty() ? "" : "; ") + ObservationText(o);
  return s;
}

pb::QueryHazardsRequest Query(const IhmCommands& o) {
  pb::QueryHazardsRequest q;
  q.set_ship(o.ship_name);
  q.set_compartment(o.compartment);
  q.set_deck(o.deck);
  if (o.frames.size() == 2) {
    q.set_has_frames(true);
    q.set_frame_lo(o.frames[0]);
    q.set_frame_hi(o.frames[1]);
  }
  for (const std::string& m : o.materials) q.add_materials(m);
  for (const std::string& c : o.classes) q.add_classes(c);
  if (o.region.size() == 6) {
    pb::AxisAlignedBox* b = q.mutable_region_ship_m();
    b->mutable_min_m()->set_x(o.region[0]);
    b->mutable_min_m()->set_y(o.region[1]);
    b->mutable_min_m()->set_z(o.region[2]);
    b->mutable_max_m()->set_x(o.region[3]);
    b->mutable_max_m()->set_y(o.region[4]);
    b->mutable_max_m()->set_z(o.region[5]);
  }
  return q;
}

int RunShip(const IhmCommands& o, client::Client& c) {
  Result<std::string> text = ReadText(o.file);
  if (!text.ok()) return Fail(text.status());
  Result<ihm::ShipDefinition> d = ingest::ParseShipDefinition(*text);
  if (!d.ok()) return Fail(Status(d.status().code(), o.file + ": " + d.status().message()));
  pb::Ship ship = ToProto(*d);
  if (!o.ship_name.empty()) ship.set_name(o.ship_name);
  Result<pb::Ship> r = c.PutShip(ship);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  std::printf("ship '%s': %d decks, %d frame-spacing rows, %d compartments, %d reference marks\n",
              r->name().c_str(), r->decks_size(), r->frame_spacing_size(), r->compartments_size(),
              r->reference_points_size());
  return 0;
}

int RunRegister(const IhmCommands& o, client::Client& c) {
  pb::RegisterSessionRequest req;
  req.set_session_id(o.session_id);
  req.set_reference_session(o.reference_session);
  req.set_max_rms_m(o.max_rms_m);
  if (!o.file.empty()) {
    Result<std::vector<pb::ReferencePoint>> pts = ReadPoints(o.file);
    if (!pts.ok()) return Fail(pts.status());
    for (const pb::ReferencePoint& p : *pts) *req.add_points() = p;
  }
  if (req.points_size() == 0 && o.reference_session.empty())
    return Fail(InvalidArgument("give --points FILE (3 or more) or --to-session SESSION"));
  Result<pb::Registration> r = c.RegisterSession(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  std::printf("session %s registered to its ship by %s (%u %s): RMS %.3f m, worst %.3f m\n",
              r->session_id().c_str(), r->method().c_str(), r->points(),
              r->method() == "points" ? "reference points" : "map points", r->rms_m(), r->max_m());
  return 0;
}

int RunName(const IhmCommands& o, client::Client& c) {
  pb::NameCompartmentRequest req;
  req.set_session_id(o.session_id);
  req.set_floor_z_m(o.floor_z_m);
  req.set_compartment_id(o.compartment_id);
  req.set_name(o.compartment);
  req.set_deck(o.deck);
  Result<pb::ShipCompartment> r = c.NameCompartment(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  std::printf("compartment %lld '%s' on %s, z %.2f..%.2f m (ship frame)\n",
              static_cast<long long>(r->id()), r->name().c_str(), r->deck().c_str(), r->z_lo_m(),
              r->z_hi_m());
  return 0;
}

int RunImport(const IhmCommands& o, client::Client& c) {
  Result<std::string> text = ReadText(o.file);
  if (!text.ok()) return Fail(text.status());
  std::string format = o.format;
  if (format.empty()) format = fs::path(o.file).extension() == ".json" ? "json" : "csv";
  pb::ImportIhmRequest req;
  req.set_ship(o.ship_name);
  req.set_format(format);
  req.set_document_name(o.document_name.empty() ? fs::path(o.file).filename().string()
                                                : o.document_name);
  req.set_content(*text);
  req.set_skip_bad_rows(o.skip_bad_rows);
  Result<pb::ImportIhmResponse> r = c.ImportIhm(req);
  if (!r.ok()) return Fail(r.status());
  const int unresolved = int(r->unresolved());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  std::printf("imported %llu of %llu rows of %s as document %lld; %d locations unresolved",
              static_cast<unsigned long long>(r->imported()),
              static_cast<unsigned long long>(r->rows()), o.file.c_str(),
              static_cast<long long>(r->document_id()), unresolved);
  std::printf(unresolved ? " (hazmap ihm unresolved --ship '%s')\n" : "\n", o.ship_name.c_str());
  for (const pb::IhmRowError& e : r->errors())
    std::printf("  skipped row %u%s: %s\n", e.row(),
                e.column().empty() ? "" : (" (" + e.column() + ")").c_str(), e.message().c_str());
  return 0;
}

int RunUnresolved(const IhmCommands& o, client::Client& c) {
  pb::QueryHazardsRequest q;
  q.set_ship(o.ship_name);
  q.set_include_unresolved(true);
  Result<pb::QueryHazardsResponse> r = c.QueryHazards(q);
  if (!r.ok()) return Fail(r.status());
  nlohmann::json j = nlohmann::json::array();
  int n = 0;
  for (const pb::HazardItem& h : r->items()) {
    if (h.location().resolved()) continue;
    ++n;
    j.push_back({{"item", h.item().id()},
                 {"row", h.item().row()},
                 {"number", h.item().number()},
                 {"name", h.item().name()},
                 {"location", h.item().location()},
                 {"reason", h.location().reason()}});
    if (!g_json)
      std::printf("item %lld (row %u, %s) %s: '%s'\n    %s\n",
                  static_cast<long long>(h.item().id()), h.item().row(), h.item().number().c_str(),
                  h.item().name().c_str(), h.item().location().c_str(),
                  h.location().reason().c_str());
  }
  if (g_json) {
    std::cout << JsonLine({{"unresolved", j}}) << "\n";
  } else {
    std::printf(n ? "%d unresolved; place them with hazmap ihm link --item ID --compartment ID | "
                    "--region ...\n"
                  : "every item has a place (%d unresolved)\n",
                n);
  }
  return 0;
}

int RunLink(const IhmCommands& o, client::Client& c) {
  if (o.rules) {
    Result<pb::LinkByRulesResponse> r = c.LinkByRules(o.ship_name);
    if (!r.ok()) return Fail(r.status());
    Say({{"links_added", r->links_added()}},
        "linked by rules: " + std::to_string(r->links_added()) + " new links");
    return 0;
  }
  if (o.reject != 0 || o.restore != 0) {
    const int64_t id = o.reject != 0 ? o.reject : o.restore;
    Status s = c.SetLinkState(id, o.reject != 0, o.note);
    if (!s.ok()) return Fail(s);
    Say({{"link", id}, {"state", o.reject ? "rejected" : "active"}},
        "link " + std::to_string(id) + (o.reject ? " rejected" : " restored"));
    return 0;
  }
  if (o.item_id == 0)
    return Fail(
        InvalidArgument("give --rules, --reject LINK, --restore LINK, or --item ID with a "
                        "target (--instance, --hotspot, --compartment or --region)"));
  pb::LinkRequest req;
  req.set_ship(o.ship_name);
  req.set_item_id(o.item_id);
  req.set_note(o.note);
  auto split = [](const std::string& s) {
    std::vector<std::string> f;
    std::stringstream ss(s);
    std::string x;
    while (std::getline(ss, x, ':')) f.push_back(x);
    return f;
  };
  try {
    if (!o.instance.empty()) {
      const std::vector<std::string> f = split(o.instance);
      if (f.size() != 2) return Fail(InvalidArgument("--instance is SESSION:INSTANCE"));
      req.mutable_instance()->set_session_id(f[0]);
      req.mutable_instance()->set_instance(uint32_t(std::stoul(f[1])));
    } else if (!o.hotspot.empty()) {
      const std::vector<std::string> f = split(o.hotspot);
      if (f.size() != 3) return Fail(InvalidArgument("--hotspot is SESSION:SPECIES:RANK"));
      req.mutable_hotspot()->set_session_id(f[0]);
      req.mutable_hotspot()->set_species(f[1]);
      req.mutable_hotspot()->set_rank(uint32_t(std::stoul(f[2])));
    } else if (o.compartment_link != 0) {
      req.set_compartment_id(o.compartment_link);
    } else if (o.region.size() == 6) {
      *req.mutable_region_ship_m() = Query(o).region_ship_m();
    } else {
      return Fail(
          InvalidArgument("--item needs a target: --instance, --hotspot, --compartment "
                          "or --region"));
    }
  } catch (const std::exception&) {
    return Fail(InvalidArgument("a link target's number is not a number"));
  }
  Result<pb::LinkResponse> r = c.Link(req);
  if (!r.ok()) return Fail(r.status());
  Say({{"link", r->link_id()}}, "link " + std::to_string(r->link_id()) + " made");
  return 0;
}

int RunQuery(const IhmCommands& o, client::Client& c) {
  Result<pb::QueryHazardsResponse> r = c.QueryHazards(Query(o));
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  std::printf("%d IHM items:\n", r->items_size());
  for (const pb::HazardItem& h : r->items())
    std::printf("  %-9s %-28s %-10s %-9s %s\n    evidence: %s\n", h.item().number().c_str(),
                h.item().name().c_str(), h.item().material().c_str(), h.item().status().c_str(),
                PlaceText(h.location()).c_str(), EvidenceText(h).c_str());
  std::printf("%d observed hazards the IHM does not list:\n", r->unlisted_size());
  for (const pb::Observation& u : r->unlisted()) std::printf("  %s\n", ObservationText(u).c_str());
  return 0;
}

// A report per compartment, Markdown or HTML.
class ReportWriter {
 public:
  explicit ReportWriter(bool html) : html_(html) {}
  void Heading(int level, const std::string& text) {
    if (html_)
      out_ << "<h" << level << ">" << Esc(text) << "</h" << level << ">\n";
    else
      out_ << std::string(size_t(level), '#') << " " << text << "\n\n";
  }
  void Para(const std::string& text) {
    out_ << (html_ ? "<p>" + Esc(text) + "</p>\n" : text + "\n\n");
  }
  void Image(const std::string& path, const std::string& alt) {
    if (html_)
      out_ << "<p><img src=\"" << Esc(path) << "\" alt=\"" << Esc(alt) << "\" width=\"800\"></p>\n";
    else
      out_ << "![" << alt << "](" << path << ")\n\n";
  }
  void Table(const std::vector<std::string>& head,
             const std::vector<std::vector<std::string>>& rows) {
    if (rows.empty()) {
      Para("(none)");
      return;
    }
    if (html_) {
      out_ << "<table border=\"1\" cellspacing=\"0\" cellpadding=\"3\"><tr>";
      for (const std::string& h : head) out_ << "<th>" << Esc(h) << "</th>";
      out_ << "</tr>\n";
      for (const auto& r : rows) {
        out_ << "<tr>";
        for (const std::string& cell : r) out_ << "<td>" << Esc(cell) << "</td>";
        out_ << "</tr>\n";
      }
      out_ << "</table>\n";
      return;
    }
    auto line = [&](const std::vector<std::string>& cells) {
      out_ << "|";
      for (std::string cell : cells) {
        for (char& ch : cell)
          if (ch == '|' || ch == '\n') ch = ' ';
        out_ << " " << cell << " |";
      }
      out_ << "\n";
    };
    line(head);
    out_ << "|";
    for (size_t k = 0; k < head.size(); ++k) out_ << "---|";
    out_ << "\n";
    for (const auto& r : rows) line(r);
    out_ << "\n";
  }
  std::string Finish(const std::string& title) const {
    if (!html_) return out_.str();
    return "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" + Esc(title) +
           "</title></head><body style=\"font-family:sans-serif\">\n" + out_.str() +
           "</body></html>\n";
  }

 private:
  static std::string Esc(const std::string& s) {
    std::string o;
    for (char ch : s)
      o += ch == '<' ? "&lt;" : ch == '>' ? "&gt;" : ch == '&' ? "&amp;" : std::string(1, ch);
    return o;
  }
  bool html_;
  std::ostringstream out_;
};

std::vector<std::string> ItemRow(const pb::HazardItem& h) {
  const pb::IhmItem& i = h.item();
  return {i.number(),
          i.name(),
          i.material_text(),
          i.status(),
          i.has_quantity() ? Fmt("%g", i.quantity()) + " " + i.unit() : "",
          i.location(),
          EvidenceText(h)};
}

int RunReport(const IhmCommands& o, client::Client& c) {
  pb::QueryHazardsRequest q;
  q.set_ship(o.ship_name);
  q.set_include_unresolved(true);
  Result<pb::QueryHazardsResponse> r = c.QueryHazards(q);
  if (!r.ok()) return Fail(r.status());
  const bool html = fs::path(o.out).extension() == ".html";
  const fs::path pictures = fs::absolute(o.out).parent_path();
  std::error_code ec;
  fs::create_directories(pictures, ec);
  ReportWriter w(html);
  const std::string title = "IHM report: " + r->ship().name();
  w.Heading(1, title);
  std::string docs;
  for (const pb::IhmDocument& d : r->documents())
    docs += (docs.empty() ? "" : ", ") + d.name() + " (" + std::to_string(d.items()) + " items, " +
            "imported " + d.imported_at() + " by " + d.imported_by() + ")";
  std::string sessions;
  for (const pb::Registration& g : r->registrations())
    sessions += (sessions.empty() ? "" : ", ") + g.session_id() + " (" + g.method() + ", RMS " +
                Fmt("%.3f m", g.rms_m()) + ")";
  w.Para("IHM documents: " + (docs.empty() ? "none" : docs) + ".");
  w.Para("Scan sessions in the ship frame: " + (sessions.empty() ? "none" : sessions) + ".");

  int placed = 0, evidenced = 0, scanned_none = 0, unscanned = 0;
  for (const pb::HazardItem& h : r->items()) {
    placed += h.location().resolved();
    evidenced += h.evidence_size() > 0;
    scanned_none += h.location().resolved() && h.evidence_size() == 0 && h.scanned();
    unscanned += h.location().resolved() && h.evidence_size() == 0 && !h.scanned();
  }
  w.Heading(2, "Summary");
  w.Table({"", "count"},
          {{"IHM items", std::to_string(r->items_size())},
           {"placed in the ship", std::to_string(placed)},
           {"with observed evidence", std::to_string(evidenced)},
           {"placed and scanned, nothing observed", std::to_string(scanned_none)},
           {"placed, not scanned yet", std::to_string(unscanned)},
           {"locations unresolved", std::to_string(r->items_size() - placed)},
           {"observed hazards the IHM does not list", std::to_string(r->unlisted_size())}});

  w.Heading(2, "Unresolved locations");
  std::vector<std::vector<std::string>> rows;
  for (const pb::HazardItem& h : r->items())
    if (!h.location().resolved())
      rows.push_back({std::to_string(h.item().row()), h.item().number(), h.item().name(),
                      h.item().location(), h.location().reason()});
  w.Table({"row", "No.", "item", "location as written", "why it has no place"}, rows);

  w.Heading(2, "Observed hazards missing from the IHM");
  rows.clear();
  for (const pb::Observation& u : r->unlisted()) {
    std::string images;
    for (const pb::ImageEvidence& e : u.images()) images += (images.empty() ? "" : ", ") + e.path();
    rows.push_back({u.kind() == "hotspot" ? u.species() + " gas" : u.class_name(), u.where(),
                    u.kind() == "hotspot" ? Fmt("peak %.1f", u.peak_value())
                                          : std::to_string(u.points()) + " pts",
                    Fmt("%.2f", u.confidence()),
                    u.session_id() + ":" + std::to_string(u.instance()), images});
  }
  w.Table({"what", "where", "size", "confidence", "session:instance", "images"}, rows);

  w.Heading(2, "IHM items without supporting observation");
  rows.clear();
  for (const pb::HazardItem& h : r->items())
    if (h.location().resolved() && h.evidence_size() == 0)
      rows.push_back({h.item().number(), h.item().name(), h.item().material_text(),
                      h.item().location(),
                      h.scanned() ? "scanned, nothing seen: sample it" : "not scanned yet"});
  w.Table({"No.", "item", "material", "location", "why"}, rows);

  // Per compartment: its items and what was seen there that no item lists.
  std::map<std::pair<std::string, std::string>, int> compartments;
  for (const pb::ShipCompartment& sc : r->ship().compartments())
    compartments[{sc.deck(), sc.name()}] = 0;
  std::set<std::string> decks_drawn;
  for (const pb::Deck& d : r->ship().decks()) {
    for (const pb::ShipCompartment& sc : r->ship().compartments()) {
      if (sc.deck() != d.name()) continue;
      std::vector<std::vector<std::string>> items, seen;
      for (const pb::HazardItem& h : r->items())
        if (h.location().compartment() == sc.name() &&
            (h.location().deck().empty() || h.location().deck() == sc.deck()))
          items.push_back(ItemRow(h));
      for (const pb::Observation& u : r->unlisted())
        if (u.compartment() == sc.name() && u.where().find(sc.deck()) != std::string::npos)
          seen.push_back({u.class_name().empty() ? u.species() : u.class_name(), u.where(),
                          std::to_string(u.points()) + " pts"});
      if (items.empty() && seen.empty()) continue;
      w.Heading(2, sc.name() + " (" + sc.deck() + ")");
      if (!o.map_dir.empty() && !decks_drawn.count(d.name()) && !r->registrations().empty()) {
        // The deck's labels from above, from the session's map on this machine.
        const pb::Registration& g = r->registrations(0);
        const double tz = g.t_ship_map(11);  // ship z = map z + tz for a level map
        pipeline::RenderOptions ro;
        ro.layer = "labels";
        // Below the deckhead plating, so what hangs under it shows.
        ro.slab_lo_m = sc.z_lo_m() - tz;
        ro.slab_hi_m = sc.z_hi_m() - tz - 0.15;
        std::string stem = "ihm_" + d.name() + ".png";
        for (char& ch : stem)
          if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '.') ch = '_';
        if (!g_json) std::fprintf(stderr, "drawing %s from the map ...\n", d.name().c_str());
        Result<pipeline::RenderResult> pic = pipeline::RenderMap(o.map_dir, pictures / stem, ro);
        if (pic.ok()) {
          w.Image(stem, d.name() + ": fused labels from above");
          decks_drawn.insert(d.name());
        } else {
          w.Para("(no picture: " + pic.status().message() + ")");
        }
      }
      w.Heading(3, "IHM items");
      w.Table({"No.", "item", "material", "status", "quantity", "location", "evidence"}, items);
      w.Heading(3, "Seen here, not in the IHM");
      w.Table({"class", "where", "size"}, seen);
    }
  }
  std::ofstream f(o.out, std::ios::binary);
  f << w.Finish(title);
  if (!f) return Fail(Internal("cannot write " + o.out));
  Say({{"out", o.out},
       {"items", r->items_size()},
       {"unresolved", r->items_size() - placed},
       {"with_evidence", evidenced},
       {"without_evidence", scanned_none + unscanned},
       {"unlisted", r->unlisted_size()}},
      "wrote " + o.out + ": " + std::to_string(r->items_size()) + " items, " +
          std::to_string(evidenced) + " with evidence, " +
          std::to_string(scanned_none + unscanned) + " without, " +
          std::to_string(r->items_size() - placed) + " unresolved, " +
          std::to_string(r->unlisted_size()) + " observed hazards not in the IHM");
  return 0;
}

}  // namespace

std::shared_ptr<IhmCommands> AddIhmCommands(CLI::App& app) {
  auto o = std::make_shared<IhmCommands>();
  o->ihm = app.add_subcommand(
      "ihm", "the Inventory of Hazardous Materials: ship frame, import, linking, reports");
  o->ihm->require_subcommand(1);
  o->ihm->fallthrough();
  o->ship = o->ihm->add_subcommand(
      "ship", "send the ship's definition (frame spacing, decks, compartments, marks; JSON)");
  o->ship->add_option("FILE", o->file, "ship.json")->required();
  o->ship->add_option("--name", o->ship_name, "the ship's name (default: the file's \"ship\")");
  o->reg = o->ihm->add_subcommand("register", "register a session's map to its ship's frame");
  o->reg->add_option("--session", o->session_id)->required();
  o->reg->add_option("--points", o->file,
                     "CSV: name,map_x,map_y,map_z[,ship_x,ship_y,ship_z] (ship_m from the "
                     "ship's marks of that name when left out)");
  o->reg->add_option("--to-session", o->reference_session,
                     "align the map to this registered session's map instead");
  o->reg->add_option("--max-rms", o->max_rms_m, "worst acceptable fit (m; default 0.1)");
  o->name = o->ihm->add_subcommand("name-compartment",
                                   "name a compartment found by `hazmap plan compartments`");
  o->name->add_option("--session", o->session_id)->required();
  o->name->add_option("--floor", o->floor_z_m, "the deck slice's floor (map z, m)")->required();
  o->name->add_option("--id", o->compartment_id, "the compartment's id on that deck")->required();
  o->name->add_option("--name", o->compartment, "e.g. \"Pump room\"")->required();
  o->name->add_option("--deck", o->deck, "the ship's deck it stands on")->required();
  o->import = o->ihm->add_subcommand("import", "import an IHM (CSV or JSON)");
  o->import->add_option("FILE", o->file)->required();
  o->import->add_option("--ship", o->ship_name)->required();
  o->import->add_option("--format", o->format, "csv | json (default: by the extension)");
  o->import->add_option("--name", o->document_name, "the document's name (default: file name)");
  o->import->add_flag("--skip-bad-rows", o->skip_bad_rows,
                      "import the good rows and list the bad (default: all or nothing)");
  o->unresolved =
      o->ihm->add_subcommand("unresolved", "items whose location has no place, and why");
  o->unresolved->add_option("--ship", o->ship_name)->required();
  o->link = o->ihm->add_subcommand("link", "link items to observations or places");
  o->link->add_option("--ship", o->ship_name)->required();
  o->link->add_flag("--rules", o->rules, "link by material rules (class and gas) in each place");
  o->link->add_option("--item", o->item_id, "the item to link by hand");
  o->link->add_option("--instance", o->instance, "SESSION:INSTANCE");
  o->link->add_option("--hotspot", o->hotspot, "SESSION:SPECIES:RANK");
  o->link->add_option("--compartment", o->compartment_link, "a compartment id: places the item");
  o->link->add_option("--region", o->region, "X0 Y0 Z0 X1 Y1 Z1 (ship frame, m): places the item")
      ->expected(6);
  o->link->add_option("--reject", o->reject, "a link that is wrong (rules do not make it again)");
  o->link->add_option("--restore", o->restore, "a rejected link that is right after all");
  o->link->add_option("--note", o->note, "why");
  o->query = o->ihm->add_subcommand("query", "IHM items and evidence by place, material or class");
  o->query->add_option("--ship", o->ship_name)->required();
  o->query->add_option("--compartment", o->compartment);
  o->query->add_option("--deck", o->deck);
  o->query->add_option("--frames", o->frames, "FROM TO")->expected(2);
  o->query->add_option("--material", o->materials, "e.g. asbestos (repeat)");
  o->query->add_option("--class", o->classes, "e.g. insulation (repeat)");
  o->query->add_option("--region", o->region, "X0 Y0 Z0 X1 Y1 Z1 (ship frame, m)")->expected(6);
  o->report = o->ihm->add_subcommand("report", "a report per compartment (.md or .html)");
  o->report->add_option("--ship", o->ship_name)->required();
  o->report->add_option("--out", o->out, "report.md or report.html")->required();
  o->report->add_option("--map-dir", o->map_dir,
                        "a registered session's map directory on this machine: adds pictures");
  o->sample = o->ihm->add_subcommand(
      "sample", "write a sample IHM and ship definition for a simulated session (offline)");
  o->sample->add_option("SIM_DIR", o->file, "a `hazmap simulate` output")->required();
  return o;
}

std::optional<int> RunIhmOfflineCommand(const IhmCommands& o) {
  if (!*o.sample) return std::nullopt;
  Result<sim::Truth> truth = sim::LoadTruth(o.file);
  if (!truth.ok()) return Fail(truth.status());
  if (Status s = sim::WriteSampleIhm(*truth, o.file); !s.ok()) return Fail(s);
  Say({{"ship", (fs::path(o.file) / sim::kIhmDir / "ship.json").string()},
       {"ihm", (fs::path(o.file) / sim::kIhmDir / "ihm.csv").string()}},
      "wrote " + (fs::path(o.file) / sim::kIhmDir).string() + "/ship.json and ihm.csv");
  return 0;
}

std::optional<int> RunIhmCommand(const IhmCommands& o, client::Client& c) {
  if (!*o.ihm) return std::nullopt;
  if (*o.ship) return RunShip(o, c);
  if (*o.reg) return RunRegister(o, c);
  if (*o.name) return RunName(o, c);
  if (*o.import) return RunImport(o, c);
  if (*o.unresolved) return RunUnresolved(o, c);
  if (*o.link) return RunLink(o, c);
  if (*o.query) return RunQuery(o, c);
  if (*o.report) return RunReport(o, c);
  return std::nullopt;
}

}  // namespace hazmap::cli
