// Catalog: ship frames, compartments, registrations and the IHM.
#include <cstdio>
#include <sstream>

#include "storage/catalog.h"
#include "storage/sqlite.h"

namespace hazmap::storage {
namespace {

std::string OutlineText(const std::vector<Eigen::Vector2d>& xy) {
  std::string out;
  char buf[64];
  for (const Eigen::Vector2d& v : xy) {
    std::snprintf(buf, sizeof buf, "%s%.17g %.17g", out.empty() ? "" : ";", v.x(), v.y());
    out += buf;
  }
  return out;
}

std::vector<Eigen::Vector2d> ParseOutline(const std::string& text) {
  std::vector<Eigen::Vector2d> out;
  std::istringstream in(text);
  std::string corner;
  while (std::getline(in, corner, ';')) {
    double x = 0, y = 0;
    if (std::sscanf(corner.c_str(), "%lf %lf", &x, &y) == 2) out.emplace_back(x, y);
  }
  return out;
}

std::string Join(const std::vector<std::string>& v) {
  std::string out;
  for (const std::string& s : v) out += (out.empty() ? "" : "|") + s;
  return out;
}

std::vector<std::string> Split(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  std::string part;
  while (std::getline(in, part, '|'))
    if (!part.empty()) out.push_back(part);
  return out;
}

std::string MatrixText(const Eigen::Isometry3d& T) {
  std::string out;
  char buf[40];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) {
      std::snprintf(buf, sizeof buf, "%s%.17g", out.empty() ? "" : " ", T.matrix()(r, c));
      out += buf;
    }
  return out;
}

Eigen::Isometry3d ParseMatrix(const std::string& text) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  std::istringstream in(text);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) in >> T.matrix()(r, c);
  return T;
}

constexpr const char* kLinkColumns =
    "l.id, l.item_id, l.kind, l.session_id, l.target, l.species, l.min_x, l.min_y, l.min_z, "
    "l.max_x, l.max_y, l.max_z, l.method, l.rule, l.state, l.linked_by, l.linked_at, l.note";

}  // namespace

Status Catalog::PutShipDefinition(const ihm::ShipDefinition& d) {
  std::lock_guard lock(mu_);
  sqlite::Transaction tx(*db_);
  HAZMAP_RETURN_IF_ERROR(tx.begin_status());
  {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("INSERT OR IGNORE INTO ships (name) VALUES (?)"));
    HAZMAP_RETURN_IF_ERROR(s.Bind(1, d.name).Run());
  }
  HAZMAP_ASSIGN_STMT(id_stmt, db_->Prepare("SELECT id FROM ships WHERE name = ?"));
  id_stmt.Bind(1, d.name);
  Result<bool> row = id_stmt.Step();
  if (!row.ok()) return row.status();
  const int64_t ship = id_stmt.Int(0);
  {
    HAZMAP_ASSIGN_STMT(
        s, db_->Prepare("UPDATE ships SET frame0_x_m = ?, top_deck_height_m = ? WHERE id = ?"));
    HAZMAP_RETURN_IF_ERROR(
        s.Bind(1, d.frame.frame0_x_m()).Bind(2, d.frame.top_deck_height_m()).Bind(3, ship).Run());
  }
  for (const char* table : {"ship_frame_spacing", "ship_decks", "ship_reference_points"}) {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare(std::string("DELETE FROM ") + table + " WHERE ship_id = ?"));
    HAZMAP_RETURN_IF_ERROR(s.Bind(1, ship).Run());
  }
  HAZMAP_ASSIGN_STMT(fs, db_->Prepare("INSERT INTO ship_frame_spacing VALUES (?, ?, ?)"));
  for (const ihm::FrameSpacing& f : d.frame.spacing()) {
    fs.Reset();
    HAZMAP_RETURN_IF_ERROR(
        fs.Bind(1, ship).Bind(2, int64_t(f.first_frame)).Bind(3, f.spacing_m).Run());
  }
  HAZMAP_ASSIGN_STMT(ds, db_->Prepare("INSERT INTO ship_decks VALUES (?, ?, ?, ?)"));
  for (const ihm::ShipDeck& k : d.frame.decks()) {
    ds.Reset();
    HAZMAP_RETURN_IF_ERROR(
        ds.Bind(1, ship).Bind(2, k.name).Bind(3, Join(k.aliases)).Bind(4, k.z_m).Run());
  }
  HAZMAP_ASSIGN_STMT(rs, db_->Prepare("INSERT INTO ship_reference_points VALUES (?, ?, ?, ?, ?)"));
  for (const ihm::ReferencePoint& p : d.reference_points) {
    rs.Reset();
    HAZMAP_RETURN_IF_ERROR(rs.Bind(1, ship)
                               .Bind(2, p.name)
                               .Bind(3, p.ship_m.x())
                               .Bind(4, p.ship_m.y())
                               .Bind(5, p.ship_m.z())
                               .Run());
  }
  // Drawn compartments: upserted by (name, deck), the ones no longer drawn removed.
  {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("CREATE TEMP TABLE IF NOT EXISTS kept (id INTEGER)"));
    HAZMAP_RETURN_IF_ERROR(s.Run());
    HAZMAP_RETURN_IF_ERROR(db_->Exec("DELETE FROM kept"));
  }
  HAZMAP_ASSIGN_STMT(
      cs, db_->Prepare("INSERT INTO ship_compartments (ship_id, name, deck, outline, z_lo, "
                       "z_hi, source) VALUES (?, ?, ?, ?, ?, ?, 'drawing') ON CONFLICT "
                       "(ship_id, name, deck) DO UPDATE SET outline = excluded.outline, "
                       "z_lo = excluded.z_lo, z_hi = excluded.z_hi, source = 'drawing' "
                       "RETURNING id"));
  HAZMAP_ASSIGN_STMT(ks, db_->Prepare("INSERT INTO kept VALUES (?)"));
  for (const ihm::ShipCompartment& c : d.compartments) {
    cs.Reset();
    cs.Bind(1, ship).Bind(2, c.name).Bind(3, c.deck).Bind(4, OutlineText(c.xy_m)).Bind(5, c.z_lo_m);
    cs.Bind(6, c.z_hi_m);
    Result<bool> r = cs.Step();
    if (!r.ok()) return r.status();
    const int64_t id = cs.Int(0);
    while (true) {  // finish the RETURNING statement
      HAZMAP_ASSIGN_OR_RETURN(bool more, cs.Step());
      if (!more) break;
    }
    ks.Reset();
    HAZMAP_RETURN_IF_ERROR(ks.Bind(1, id).Run());
  }
  {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("DELETE FROM ship_compartments WHERE ship_id = ? AND "
                                       "source = 'drawing' AND id NOT IN (SELECT id FROM kept)"));
    HAZMAP_RETURN_IF_ERROR(s.Bind(1, ship).Run());
  }
  return tx.Commit();
}

Result<std::optional<ihm::ShipDefinition>> Catalog::GetShipDefinition(const std::string& ship) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(
      s, db_->Prepare("SELECT id, frame0_x_m, top_deck_height_m FROM ships WHERE name = ?"));
  s.Bind(1, ship);
  HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return std::optional<ihm::ShipDefinition>();
  const int64_t id = s.Int(0);
  const double frame0 = s.Double(1), top = s.Double(2);
  std::vector<ihm::FrameSpacing> spacing;
  HAZMAP_ASSIGN_STMT(
      f, db_->Prepare("SELECT first_frame, spacing_m FROM ship_frame_spacing WHERE ship_id = ?"));
  f.Bind(1, id);
  for (Result<bool> r = f.Step(); r.ok() && *r; r = f.Step())
    spacing.push_back({int(f.Int(0)), f.Double(1)});
  if (spacing.empty()) return std::optional<ihm::ShipDefinition>();
  std::vector<ihm::ShipDeck> decks;
  HAZMAP_ASSIGN_STMT(k,
                     db_->Prepare("SELECT name, aliases, z_m FROM ship_decks WHERE ship_id = ?"));
  k.Bind(1, id);
  for (Result<bool> r = k.Step(); r.ok() && *r; r = k.Step())
    decks.push_back({k.Text(0), Split(k.Text(1)), k.Double(2)});
  Result<ihm::ShipFrame> frame =
      ihm::ShipFrame::Make(frame0, std::move(spacing), std::move(decks), top);
  if (!frame.ok()) return DataLoss("ship '" + ship + "': " + frame.status().message());
  ihm::ShipDefinition d;
  d.name = ship;
  d.frame = *frame;
  HAZMAP_ASSIGN_STMT(c, db_->Prepare("SELECT id, name, deck, outline, z_lo, z_hi, source FROM "
                                     "ship_compartments WHERE ship_id = ? ORDER BY id"));
  c.Bind(1, id);
  for (Result<bool> r = c.Step(); r.ok() && *r; r = c.Step())
    d.compartments.push_back({c.Int(0), c.Text(1), c.Text(2), ParseOutline(c.Text(3)), c.Double(4),
                              c.Double(5), c.Text(6)});
  HAZMAP_ASSIGN_STMT(
      p, db_->Prepare("SELECT name, x, y, z FROM ship_reference_points WHERE ship_id = ?"));
  p.Bind(1, id);
  for (Result<bool> r = p.Step(); r.ok() && *r; r = p.Step()) {
    ihm::ReferencePoint rp;
    rp.name = p.Text(0);
    rp.ship_m = {p.Double(1), p.Double(2), p.Double(3)};
    d.reference_points.push_back(rp);
  }
  return std::optional<ihm::ShipDefinition>(std::move(d));
}

Result<ihm::ShipCompartment> Catalog::PutCompartment(const std::string& ship,
                                                     ihm::ShipCompartment c) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("INSERT INTO ship_compartments (ship_id, name, deck, outline, "
                                     "z_lo, z_hi, source) VALUES ((SELECT id FROM ships WHERE "
                                     "name = ?), ?, ?, ?, ?, ?, ?) ON CONFLICT (ship_id, name, "
                                     "deck) DO UPDATE SET outline = excluded.outline, z_lo = "
                                     "excluded.z_lo, z_hi = excluded.z_hi, source = "
                                     "excluded.source RETURNING id"));
  s.Bind(1, ship).Bind(2, c.name).Bind(3, c.deck).Bind(4, OutlineText(c.xy_m)).Bind(5, c.z_lo_m);
  s.Bind(6, c.z_hi_m).Bind(7, c.source);
  Result<bool> r = s.Step();
  if (!r.ok()) return r.status();
  c.id = s.Int(0);
  Result<bool> done = s.Step();
  if (!done.ok()) return done.status();
  return c;
}

Status Catalog::PutRegistration(const RegistrationRecord& g) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("INSERT OR REPLACE INTO session_registrations VALUES (?, ?, "
                                     "?, ?, ?, ?, ?, ?, ?)"));
  return s.Bind(1, g.session_id)
      .Bind(2, MatrixText(g.T_ship_map))
      .Bind(3, g.method)
      .Bind(4, g.reference_session)
      .Bind(5, int64_t(g.points))
      .Bind(6, g.rms_m)
      .Bind(7, g.max_m)
      .Bind(8, g.registered_by)
      .Bind(9, g.registered_at.empty() ? NowIso8601() : g.registered_at)
      .Run();
}

Result<std::optional<RegistrationRecord>> Catalog::GetRegistration(const std::string& session_id) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT t_ship_map, method, reference_session, points, rms_m, "
                                     "max_m, registered_by, registered_at FROM "
                                     "session_registrations WHERE session_id = ?"));
  s.Bind(1, session_id);
  HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return std::optional<RegistrationRecord>();
  RegistrationRecord g;
  g.session_id = session_id;
  g.T_ship_map = ParseMatrix(s.Text(0));
  g.method = s.Text(1);
  g.reference_session = s.Text(2);
  g.points = uint32_t(s.Int(3));
  g.rms_m = s.Double(4);
  g.max_m = s.Double(5);
  g.registered_by = s.Text(6);
  g.registered_at = s.Text(7);
  return std::optional<RegistrationRecord>(g);
}

Result<int64_t> Catalog::AddIhmDocument(const std::string& ship, const IhmDocumentRecord& doc,
                                        const std::vector<ihm::IhmItem>& items) {
  std::lock_guard lock(mu_);
  sqlite::Transaction tx(*db_);
  HAZMAP_RETURN_IF_ERROR(tx.begin_status());
  {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("INSERT OR IGNORE INTO ships (name) VALUES (?)"));
    HAZMAP_RETURN_IF_ERROR(s.Bind(1, ship).Run());
  }
  {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("INSERT INTO ihm_documents (ship_id, name, format, sha256, "
                                       "rows, imported_by, imported_at) VALUES ((SELECT id FROM "
                                       "ships WHERE name = ?), ?, ?, ?, ?, ?, ?)"));
    HAZMAP_RETURN_IF_ERROR(s.Bind(1, ship)
                               .Bind(2, doc.name)
                               .Bind(3, doc.format)
                               .Bind(4, doc.sha256)
                               .Bind(5, int64_t(doc.rows))
                               .Bind(6, doc.imported_by)
                               .Bind(7, NowIso8601())
                               .Run());
  }
  const int64_t id = db_->LastInsertRowId();
  HAZMAP_ASSIGN_STMT(s,
                     db_->Prepare("INSERT INTO ihm_items (document_id, row, part, number, name, "
                                  "location, material_text, material, parts_where_used, "
                                  "quantity, unit, status, source_document, source_page, "
                                  "remarks) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
  for (const ihm::IhmItem& it : items) {
    s.Reset();
    s.Bind(1, id).Bind(2, int64_t(it.row)).Bind(3, it.part).Bind(4, it.number).Bind(5, it.name);
    s.Bind(6, it.location)
        .Bind(7, it.material_text)
        .Bind(8, it.material)
        .Bind(9, it.parts_where_used);
    if (it.quantity) {
      s.Bind(10, *it.quantity);
    } else {
      s.BindNull(10);
    }
    s.Bind(11, it.unit).Bind(12, it.status).Bind(13, it.source_document).Bind(14, it.source_page);
    HAZMAP_RETURN_IF_ERROR(s.Bind(15, it.remarks).Run());
  }
  HAZMAP_RETURN_IF_ERROR(tx.Commit());
  return id;
}

Result<std::vector<IhmDocumentRecord>> Catalog::ListIhmDocuments(const std::string& ship) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(
      s, db_->Prepare("SELECT d.id, d.name, d.format, d.sha256, d.rows, (SELECT COUNT(*) FROM "
                      "ihm_items i WHERE i.document_id = d.id), d.imported_by, d.imported_at FROM "
                      "ihm_documents d JOIN ships sh ON sh.id = d.ship_id WHERE sh.name = ? "
                      "ORDER BY d.id"));
  s.Bind(1, ship);
  std::vector<IhmDocumentRecord> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    out.push_back({s.Int(0), s.Text(1), s.Text(2), s.Text(3), uint64_t(s.Int(4)),
                   uint64_t(s.Int(5)), s.Text(6), s.Text(7)});
  }
  return out;
}

Result<std::vector<ihm::IhmItem>> Catalog::ListIhmItems(const std::string& ship) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(
      s, db_->Prepare("SELECT i.id, i.document_id, i.row, i.part, i.number, i.name, i.location, "
                      "i.material_text, i.material, i.parts_where_used, i.quantity, i.unit, "
                      "i.status, i.source_document, i.source_page, i.remarks FROM ihm_items i "
                      "JOIN ihm_documents d ON d.id = i.document_id JOIN ships sh ON sh.id = "
                      "d.ship_id WHERE sh.name = ? ORDER BY i.document_id, i.row"));
  s.Bind(1, ship);
  std::vector<ihm::IhmItem> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    ihm::IhmItem it;
    it.id = s.Int(0);
    it.document_id = s.Int(1);
    it.row = size_t(s.Int(2));
    it.part = s.Text(3);
    it.number = s.Text(4);
    it.name = s.Text(5);
    it.location = s.Text(6);
    it.material_text = s.Text(7);
    it.material = s.Text(8);
    it.parts_where_used = s.Text(9);
    if (!s.IsNull(10)) it.quantity = s.Double(10);
    it.unit = s.Text(11);
    it.status = s.Text(12);
    it.source_document = s.Text(13);
    it.source_page = s.Text(14);
    it.remarks = s.Text(15);
    out.push_back(std::move(it));
  }
  return out;
}

Result<int64_t> Catalog::PutLink(const IhmLinkRecord& l, bool keep_existing) {
  std::lock_guard lock(mu_);
  const std::string sql =
      std::string(
          "INSERT INTO ihm_links (item_id, kind, session_id, target, species, min_x, min_y, "
          "min_z, max_x, max_y, max_z, method, rule, state, linked_by, linked_at, note) "
          "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (item_id, "
          "kind, session_id, species, target, min_x, min_y, min_z, max_x, max_y, max_z) ") +
      (keep_existing ? "DO NOTHING"
                     : "DO UPDATE SET method = excluded.method, rule = excluded.rule, state = "
                       "excluded.state, linked_by = excluded.linked_by, linked_at = "
                       "excluded.linked_at, note = excluded.note") +
      " RETURNING id";
  HAZMAP_ASSIGN_STMT(s, db_->Prepare(sql));
  s.Bind(1, l.item_id).Bind(2, l.kind).Bind(3, l.session_id).Bind(4, l.target).Bind(5, l.species);
  for (int a = 0; a < 3; ++a) {
    s.Bind(6 + a, l.region_ship_m.min_m[a]);
    s.Bind(9 + a, l.region_ship_m.max_m[a]);
  }
  s.Bind(12, l.method).Bind(13, l.rule).Bind(14, StateName(l.state)).Bind(15, l.linked_by);
  s.Bind(16, l.linked_at.empty() ? NowIso8601() : l.linked_at).Bind(17, l.note);
  HAZMAP_ASSIGN_OR_RETURN(bool r, s.Step());
  if (!r) return int64_t{0};
  const int64_t id = s.Int(0);
  Result<bool> done = s.Step();
  if (!done.ok()) return done.status();
  return id;
}

Result<std::vector<IhmLinkRecord>> Catalog::ListLinks(const std::string& ship) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(
      s, db_->Prepare(std::string("SELECT ") + kLinkColumns +
                      " FROM ihm_links l JOIN ihm_items i ON i.id = l.item_id JOIN ihm_documents "
                      "d ON d.id = i.document_id JOIN ships sh ON sh.id = d.ship_id WHERE sh.name "
                      "= ? ORDER BY l.id"));
  s.Bind(1, ship);
  std::vector<IhmLinkRecord> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    IhmLinkRecord l;
    l.id = s.Int(0);
    l.item_id = s.Int(1);
    l.kind = s.Text(2);
    l.session_id = s.Text(3);
    l.target = s.Int(4);
    l.species = s.Text(5);
    for (int a = 0; a < 3; ++a) l.region_ship_m.min_m[a] = s.Double(6 + a);
    for (int a = 0; a < 3; ++a) l.region_ship_m.max_m[a] = s.Double(9 + a);
    l.method = s.Text(12);
    l.rule = s.Text(13);
    l.state = ParseLinkState(s.Text(14)).value_or(LinkState::kActive);
    l.linked_by = s.Text(15);
    l.linked_at = s.Text(16);
    l.note = s.Text(17);
    out.push_back(std::move(l));
  }
  return out;
}

Status Catalog::SetLinkState(int64_t link_id, LinkState state, const std::string& by,
                             const std::string& note) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("UPDATE ihm_links SET state = ?, linked_by = ?, linked_at = "
                                     "?, note = ?, method = 'hand' WHERE id = ?"));
  HAZMAP_RETURN_IF_ERROR(s.Bind(1, StateName(state))
                             .Bind(2, by)
                             .Bind(3, NowIso8601())
                             .Bind(4, note)
                             .Bind(5, link_id)
                             .Run());
  if (db_->Changes() == 0) return NotFound("no IHM link with id " + std::to_string(link_id));
  return Status::Ok();
}

}  // namespace hazmap::storage
