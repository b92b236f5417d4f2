#include "ingest/ihm_file.h"

#include <algorithm>
#include <cctype>
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>

#include "processing/core/text_words.h"
#include "processing/ihm/hazard_materials.h"

namespace hazmap::ingest {
namespace {

using nlohmann::json;

std::string Trim(std::string_view s) {
  size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return std::string(s.substr(a, b - a));
}

// Where `text` stops being UTF-8 (a byte offset), or npos. Overlong forms,
// surrogates and code points past U+10FFFF count as invalid, as in RFC 3629.
size_t FirstNonUtf8(std::string_view text) {
  for (size_t i = 0; i < text.size();) {
    const auto b = [&](size_t k) { return static_cast<unsigned char>(text[k]); };
    const unsigned char c = b(i);
    const size_t len = c < 0x80           ? 1
                       : (c >> 5) == 0x6  ? 2
                       : (c >> 4) == 0xE  ? 3
                       : (c >> 3) == 0x1E ? 4
                                          : 0;
    if (len == 0 || i + len > text.size()) return i;
    uint32_t cp = len == 1 ? c : c & (0x7F >> len);
    for (size_t k = 1; k < len; ++k) {
      if ((b(i + k) & 0xC0) != 0x80) return i;
      cp = (cp << 6) | (b(i + k) & 0x3F);
    }
    const uint32_t min_cp[] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < min_cp[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return i;
    i += len;
  }
  return std::string_view::npos;
}

// RFC 4180 records with the line each starts on.
struct CsvRecord {
  size_t line = 0;
  std::vector<std::string> fields;
};
Result<std::vector<CsvRecord>> ReadCsv(std::string_view text) {
  if (text.substr(0, 3) == "\xef\xbb\xbf") text.remove_prefix(3);
  // Names and locations go out in protobuf strings and JSON, which must be
  // UTF-8: a file saved as Latin-1 or Windows-1252 is refused, not mangled.
  if (const size_t bad = FirstNonUtf8(text); bad != std::string_view::npos)
    return InvalidArgument("line " +
                           std::to_string(1 + std::count(text.begin(), text.begin() + bad, '\n')) +
                           ": the IHM file is not UTF-8 text; save it as \"CSV UTF-8\" or "
                           "convert it (iconv -f WINDOWS-1252 -t UTF-8)");
  std::vector<CsvRecord> out;
  CsvRecord rec{1, {}};
  std::string field;
  bool quoted = false, any = false;
  size_t line = 1;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') {
        field += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        if (c == '\n') ++line;
        field += c;
      }
      continue;
    }
    if (c == '"' && Trim(field).empty()) {
      field.clear();
      quoted = any = true;
    } else if (c == ',' || c == ';') {
      rec.fields.push_back(Trim(field));
      field.clear();
      any = true;
    } else if (c == '\n' || c == '\r') {
      if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
      rec.fields.push_back(Trim(field));
      field.clear();
      const bool blank = std::all_of(rec.fields.begin(), rec.fields.end(),
                                     [](const std::string& f) { return f.empty(); });
      if (!blank) out.push_back(std::move(rec));
      rec = CsvRecord{++line, {}};
      any = false;
    } else {
      field += c;
      any = true;
    }
  }
  if (quoted)
    return InvalidArgument("line " + std::to_string(rec.line) + ": a quote is not closed");
  if (any || !field.empty()) {
    rec.fields.push_back(Trim(field));
    out.push_back(std::move(rec));
  }
  return out;
}

enum class Column {
  kNumber,
  kPart,
  kName,
  kLocation,
  kMaterial,
  kParts,
  kQuantity,
  kUnit,
  kStatus,
  kSource,
  kPage,
  kRemarks,
  kIgnored
};

Column ColumnOf(const std::string& header) {
  static const std::map<std::string, Column> kNames = {
      {"no", Column::kNumber},
      {"item", Column::kNumber},
      {"itemno", Column::kNumber},
      {"number", Column::kNumber},
      {"part", Column::kPart},
      {"table", Column::kPart},
      {"nameofequipmentandmachinery", Column::kName},
      {"applicationofpaint", Column::kName},
      {"nameofstructuralelement", Column::kName},
      {"name", Column::kName},
      {"description", Column::kName},
      {"itemname", Column::kName},
      {"location", Column::kLocation},
      {"materials", Column::kMaterial},
      {"material", Column::kMaterial},
      {"materialsclassificationinappendix1", Column::kMaterial},
      {"hazardousmaterial", Column::kMaterial},
      {"partswhereused", Column::kParts},
      {"approximatequantity", Column::kQuantity},
      {"quantity", Column::kQuantity},
      {"qty", Column::kQuantity},
      {"unit", Column::kUnit},
      {"status", Column::kStatus},
      {"sourcedocument", Column::kSource},
      {"source", Column::kSource},
      {"document", Column::kSource},
      {"page", Column::kPage},
      {"remarks", Column::kRemarks},
      {"nameofpaint", Column::kRemarks}};
  const auto it = kNames.find(Squash(header));
  return it == kNames.end() ? Column::kIgnored : it->second;
}

// "Part I-2", "I 2", "1-2", "ii", "III-3": the canonical part, or "".
std::string NormalisePart(std::string_view text) {
  std::string s = Squash(text);
  if (s.rfind("part", 0) == 0) s = s.substr(4);
  static const std::map<std::string, std::string> kParts = {
      {"i1", "I-1"},     {"11", "I-1"},   {"i2", "I-2"},     {"12", "I-2"},     {"i3", "I-3"},
      {"13", "I-3"},     {"ii", "II"},    {"2", "II"},       {"iii1", "III-1"}, {"31", "III-1"},
      {"iii2", "III-2"}, {"32", "III-2"}, {"iii3", "III-3"}, {"33", "III-3"}};
  const auto it = kParts.find(s);
  return it == kParts.end() ? "" : it->second;
}

std::string KnownMaterials() {
  std::string out;
  for (const ihm::HazardMaterial& m : ihm::HazardMaterials())
    out += (out.empty() ? "" : ", ") + m.key;
  return out;
}

// Fills and checks one item from its raw values; problems go to `errors`.
void CheckItem(ihm::IhmItem& item, const std::string& part_text, const std::string& quantity_text,
               const std::string& status_text, std::vector<IhmRowError>& errors) {
  auto fail = [&](const char* column, std::string message) {
    errors.push_back({item.row, column, std::move(message)});
  };
  if (item.name.empty()) fail("Name", "no name of the item");
  if (item.location.empty()) fail("Location", "no location");
  const ihm::HazardMaterial* m = nullptr;
  if (item.material_text.empty()) {
    fail("Materials", "no material");
  } else if (m = ihm::FindMaterial(item.material_text); m == nullptr) {
    fail("Materials", "'" + item.material_text +
                          "' is not a hazardous material of the IHM guidelines (known: " +
                          KnownMaterials() + ")");
  } else {
    item.material = m->key;
  }
  if (!part_text.empty()) {
    item.part = NormalisePart(part_text);
    if (item.part.empty())
      fail("Part",
           "'" + part_text + "' is not an IHM part (I-1, I-2, I-3, II, III-1, III-2, III-3)");
  } else if (m != nullptr) {
    item.part = m->table == "II" ? "II" : m->table == "III" ? "III-1" : "I-2";
  }
  if (!quantity_text.empty()) {
    std::string q = quantity_text;
    for (const char* prefix : {"approx.", "approx", "ca.", "ca", "~", "abt.", "about"})
      if (Squash(q.substr(0, std::string(prefix).size())) == Squash(prefix) &&
          q.rfind(prefix, 0) == 0) {
        q = Trim(q.substr(std::string(prefix).size()));
        break;
      }
    std::replace(q.begin(), q.end(), ',', '.');
    size_t used = 0;
    try {
      item.quantity = std::stod(q, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || !(*item.quantity >= 0)) {
      item.quantity.reset();
      fail("Approximate quantity", "'" + quantity_text + "' is not a quantity");
    } else if (used < q.size() && item.unit.empty()) {
      item.unit = Trim(q.substr(used));  // "12 kg" in one cell
    }
  }
  const std::string st = Squash(status_text);
  if (st.empty() || st == "contained" || st == "confirmed" || st == "c") {
    item.status = "contained";
  } else if (st == "pchm" || st == "potentiallycontaining" || st == "suspected" || st == "p") {
    item.status = "pchm";
  } else if (st == "removed") {
    item.status = "removed";
  } else {
    fail("Status", "'" + status_text + "' is not a status (contained, pchm, removed)");
  }
}

std::string JsonText(const json& j, const char* key) {
  if (!j.contains(key) || j[key].is_null()) return "";
  if (j[key].is_string()) return Trim(j[key].get<std::string>());
  return j[key].dump();
}

Result<Eigen::Vector3d> Vec3(const json& j, const std::string& what) {
  if (!j.is_array() || j.size() != 3 || !j[0].is_number() || !j[1].is_number() || !j[2].is_number())
    return InvalidArgument(what + " is not [x, y, z] in metres");
  return Eigen::Vector3d(j[0].get<double>(), j[1].get<double>(), j[2].get<double>());
}

}  // namespace

Result<IhmDocument> ParseIhmCsv(std::string_view text) {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<CsvRecord> records, ReadCsv(text));
  if (records.empty()) return InvalidArgument("the IHM file is empty");
  const CsvRecord& header = records.front();
  std::vector<Column> columns;
  for (const std::string& h : header.fields) columns.push_back(ColumnOf(h));
  for (auto [c, name] :
       {std::pair{Column::kLocation, "Location"}, std::pair{Column::kMaterial, "Materials"},
        std::pair{Column::kName, "Name of equipment and machinery (or Name)"}})
    if (std::find(columns.begin(), columns.end(), c) == columns.end())
      return InvalidArgument("the IHM file's header (line " + std::to_string(header.line) +
                             ") has no '" + name + "' column");
  IhmDocument doc;
  for (size_t r = 1; r < records.size(); ++r) {
    const CsvRecord& rec = records[r];
    ++doc.rows;
    ihm::IhmItem item;
    item.row = rec.line;
    std::string part, quantity, status;
    if (rec.fields.size() > columns.size()) {
      doc.errors.push_back({rec.line, "",
                            std::to_string(rec.fields.size()) + " cells, the header has " +
                                std::to_string(columns.size()) + ": quote cells that hold commas"});
      continue;
    }
    for (size_t k = 0; k < rec.fields.size(); ++k) {
      const std::string& v = rec.fields[k];
      switch (columns[k]) {
        case Column::kNumber:
          item.number = v;
          break;
        case Column::kPart:
          part = v;
          break;
        case Column::kName:
          if (item.name.empty()) item.name = v;
          break;
        case Column::kLocation:
          item.location = v;
          break;
        case Column::kMaterial:
          item.material_text = v;
          break;
        case Column::kParts:
          item.parts_where_used = v;
          break;
        case Column::kQuantity:
          quantity = v;
          break;
        case Column::kUnit:
          item.unit = v;
          break;
        case Column::kStatus:
          status = v;
          break;
        case Column::kSource:
          item.source_document = v;
          break;
        case Column::kPage:
          item.source_page = v;
          break;
        case Column::kRemarks:
          item.remarks += (item.remarks.empty() ? "" : "; ") + v;
          break;
        case Column::kIgnored:
          break;
      }
    }
    const size_t errors = doc.errors.size();
    CheckItem(item, part, quantity, status, doc.errors);
    if (doc.errors.size() == errors) doc.items.push_back(std::move(item));
  }
  return doc;
}

Result<IhmDocument> ParseIhmJson(std::string_view text) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("the IHM file is not JSON: ") + e.what());
  }
  const json* items = j.is_array() ? &j : j.contains("items") ? &j["items"] : nullptr;
  if (items == nullptr || !items->is_array())
    return InvalidArgument("the IHM JSON has no \"items\" array");
  IhmDocument doc;
  for (size_t k = 0; k < items->size(); ++k) {
    const json& e = (*items)[k];
    ++doc.rows;
    ihm::IhmItem item;
    item.row = k + 1;
    if (!e.is_object()) {
      doc.errors.push_back({item.row, "", "not an object"});
      continue;
    }
    item.number = JsonText(e, "number");
    item.name = JsonText(e, "name");
    item.location = JsonText(e, "location");
    item.material_text = JsonText(e, "material");
    item.parts_where_used = JsonText(e, "parts_where_used");
    item.unit = JsonText(e, "unit");
    item.source_document = JsonText(e, "source_document");
    item.source_page = JsonText(e, "source_page");
    item.remarks = JsonText(e, "remarks");
    const size_t errors = doc.errors.size();
    CheckItem(item, JsonText(e, "part"), JsonText(e, "quantity"), JsonText(e, "status"),
              doc.errors);
    if (doc.errors.size() == errors) doc.items.push_back(std::move(item));
  }
  return doc;
}

Result<ihm::ShipDefinition> ParseShipDefinition(std::string_view text) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("the ship definition is not JSON: ") + e.what());
  }
  if (!j.is_object()) return InvalidArgument("the ship definition is not a JSON object");
  ihm::ShipDefinition d;
  try {
    d.name = j.value("ship", "");
    std::vector<ihm::FrameSpacing> spacing;
    for (const json& s : j.value("frame_spacing", json::array()))
      spacing.push_back({s.at("from_frame").get<int>(), s.at("spacing_m").get<double>()});
    std::vector<ihm::ShipDeck> decks;
    for (const json& e : j.value("decks", json::array()))
      decks.push_back({e.at("name").get<std::string>(),
                       e.value("aliases", std::vector<std::string>{}), e.at("z_m").get<double>()});
    HAZMAP_ASSIGN_OR_RETURN(
        ihm::ShipFrame frame,
        ihm::ShipFrame::Make(j.value("frame0_x_m", 0.0), std::move(spacing), std::move(decks),
                             j.value("top_deck_height_m", 3.0)));
    d.frame = frame;
    for (const json& c : j.value("compartments", json::array())) {
      ihm::ShipCompartment sc;
      sc.name = Trim(c.at("name").get<std::string>());
      sc.deck = c.at("deck").get<std::string>();
      const std::string what = "compartment '" + sc.name + "'";
      if (sc.name.empty()) return InvalidArgument("a compartment has no name");
      if (d.frame.FindDeck(sc.deck) < 0)
        return InvalidArgument(what + " stands on deck '" + sc.deck +
                               "', which is not in \"decks\"");
      sc.deck = d.frame.decks()[size_t(d.frame.FindDeck(sc.deck))].name;
      for (const json& v : c.at("outline_m")) {
        if (!v.is_array() || v.size() != 2)
          return InvalidArgument(what + ": outline corners are [x, y] in metres");
        sc.xy_m.emplace_back(v[0].get<double>(), v[1].get<double>());
      }
      if (sc.xy_m.size() < 3) return InvalidArgument(what + " has fewer than 3 outline corners");
      const json& z = c.at("z_m");
      if (!z.is_array() || z.size() != 2 || !(z[0].get<double>() < z[1].get<double>()))
        return InvalidArgument(what + ": z_m is [lo, hi] with lo < hi");
      sc.z_lo_m = z[0].get<double>();
      sc.z_hi_m = z[1].get<double>();
      sc.source = c.value("source", "drawing");
      for (const ihm::ShipCompartment& o : d.compartments)
        if (Squash(o.name) == Squash(sc.name) && o.deck == sc.deck)
          return InvalidArgument("two compartments '" + sc.name + "' on " + sc.deck);
      d.compartments.push_back(std::move(sc));
    }
    for (const json& r : j.value("reference_points", json::array())) {
      ihm::ReferencePoint p;
      p.name = r.at("name").get<std::string>();
      HAZMAP_ASSIGN_OR_RETURN(Eigen::Vector3d v,
                              Vec3(r.at("ship_m"), "reference point '" + p.name + "' ship_m"));
      p.ship_m = v;
      d.reference_points.push_back(std::move(p));
    }
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("the ship definition: ") + e.what());
  }
  return d;
}

std::string ShipDefinitionJson(const ihm::ShipDefinition& d) {
  json j;
  j["ship"] = d.name;
  j["frame0_x_m"] = d.frame.frame0_x_m();
  j["top_deck_height_m"] = d.frame.top_deck_height_m();
  for (const ihm::FrameSpacing& s : d.frame.spacing())
    j["frame_spacing"].push_back({{"from_frame", s.first_frame}, {"spacing_m", s.spacing_m}});
  for (const ihm::ShipDeck& k : d.frame.decks())
    j["decks"].push_back({{"name", k.name}, {"aliases", k.aliases}, {"z_m", k.z_m}});
  j["compartments"] = json::array();
  for (const ihm::ShipCompartment& c : d.compartments) {
    json outline = json::array();
    for (const Eigen::Vector2d& v : c.xy_m) outline.push_back({v.x(), v.y()});
    j["compartments"].push_back({{"name", c.name},
                                 {"deck", c.deck},
                                 {"outline_m", outline},
                                 {"z_m", {c.z_lo_m, c.z_hi_m}},
                                 {"source", c.source}});
  }
  j["reference_points"] = json::array();
  for (const ihm::ReferencePoint& p : d.reference_points)
    j["reference_points"].push_back(
        {{"name", p.name}, {"ship_m", {p.ship_m.x(), p.ship_m.y(), p.ship_m.z()}}});
  return j.dump(1);
}

}  // namespace hazmap::ingest
