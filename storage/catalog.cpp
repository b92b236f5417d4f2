#include "storage/catalog.h"

#include <chrono>
#include <cstdio>
#include <ctime>
#include <map>
#include <sstream>

#include "storage/sqlite.h"

namespace hazmap::storage {
namespace {

using sqlite::Statement;

// Migration k takes the schema from version k to k+1. Append only.
const char* const kMigrations[] = {
    R"sql(
CREATE TABLE ships (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE
);
CREATE TABLE uploads (
  id TEXT PRIMARY KEY,
  manifest_sha256 TEXT NOT NULL,
  state TEXT NOT NULL CHECK (state IN ('open', 'committed', 'failed')),
  error TEXT NOT NULL DEFAULT '',
  created_at TEXT NOT NULL,
  updated_at TEXT NOT NULL
);
CREATE UNIQUE INDEX uploads_open_manifest ON uploads (manifest_sha256) WHERE state = 'open';
CREATE TABLE upload_files (
  upload_id TEXT NOT NULL REFERENCES uploads (id) ON DELETE CASCADE,
  path TEXT NOT NULL,
  size_bytes INTEGER NOT NULL CHECK (size_bytes >= 0),
  sha256 TEXT NOT NULL,
  complete INTEGER NOT NULL DEFAULT 0,
  PRIMARY KEY (upload_id, path)
);
CREATE TABLE sessions (
  id TEXT PRIMARY KEY,
  ship_id INTEGER NOT NULL REFERENCES ships (id),
  name TEXT NOT NULL,
  rig TEXT NOT NULL DEFAULT '',
  started TEXT NOT NULL DEFAULT '',
  state TEXT NOT NULL CHECK (state IN ('processing', 'ready', 'failed')),
  frame_count INTEGER NOT NULL,
  raw_bytes INTEGER NOT NULL,
  created_at TEXT NOT NULL,
  upload_id TEXT REFERENCES uploads (id) ON DELETE SET NULL
);
CREATE TABLE frames (
  session_id TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  idx INTEGER NOT NULL,
  path TEXT NOT NULL,
  stamp_s REAL NOT NULL,
  PRIMARY KEY (session_id, idx)
);
CREATE TABLE poses (
  session_id TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  source TEXT NOT NULL,  -- 'input' as uploaded; later stages add their own
  idx INTEGER NOT NULL,
  stamp_s REAL NOT NULL,
  x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
  qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL, qw REAL NOT NULL,
  PRIMARY KEY (session_id, source, idx)
);
CREATE TABLE jobs (
  id TEXT PRIMARY KEY,
  session_id TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  kind TEXT NOT NULL,
  state TEXT NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
  stage TEXT NOT NULL DEFAULT '',
  fraction REAL NOT NULL DEFAULT 0,
  message TEXT NOT NULL DEFAULT '',
  error TEXT NOT NULL DEFAULT '',
  attempts INTEGER NOT NULL DEFAULT 0,
  options_json TEXT NOT NULL DEFAULT '{}',
  created_at TEXT NOT NULL,
  updated_at TEXT NOT NULL
);
CREATE INDEX jobs_state ON jobs (state, created_at);
CREATE INDEX jobs_session ON jobs (session_id, created_at);
CREATE TABLE maps (
  session_id TEXT PRIMARY KEY REFERENCES sessions (id) ON DELETE CASCADE,
  point_count INTEGER NOT NULL,
  voxel_size_m REAL NOT NULL,
  min_x REAL NOT NULL, min_y REAL NOT NULL, min_z REAL NOT NULL,
  max_x REAL NOT NULL, max_y REAL NOT NULL, max_z REAL NOT NULL,
  attributes TEXT NOT NULL,  -- comma separated
  file TEXT NOT NULL,
  created_at TEXT NOT NULL
);
)sql",
    // 2: gas hotspots of a session's map, hottest first per species.
    R"sql(
CREATE TABLE gas_hotspots (
  session_id TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  species TEXT NOT NULL,
  rank INTEGER NOT NULL,
  threshold REAL NOT NULL,
  peak_value REAL NOT NULL,
  mean_value REAL NOT NULL,
  peak_cell_x REAL NOT NULL, peak_cell_y REAL NOT NULL, peak_cell_z REAL NOT NULL,
  source_x REAL NOT NULL, source_y REAL NOT NULL, source_z REAL NOT NULL,
  source_uncertainty_m REAL NOT NULL,
  source_value REAL NOT NULL,
  centroid_x REAL NOT NULL, centroid_y REAL NOT NULL, centroid_z REAL NOT NULL,
  min_x REAL NOT NULL, min_y REAL NOT NULL, min_z REAL NOT NULL,
  max_x REAL NOT NULL, max_y REAL NOT NULL, max_z REAL NOT NULL,
  volume_m3 REAL NOT NULL,
  cell_count INTEGER NOT NULL,
  readings TEXT NOT NULL,  -- reading indices (gas.json), comma separated
  confidence REAL NOT NULL,
  PRIMARY KEY (session_id, species, rank)
);
)sql",
    // 3: label instances (connected components of a class) and the images
    // that show them, best first.
    R"sql(
CREATE TABLE label_instances (
  session_id TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  instance INTEGER NOT NULL,
  label INTEGER NOT NULL,
  class_name TEXT NOT NULL,
  min_x REAL NOT NULL, min_y REAL NOT NULL, min_z REAL NOT NULL,
  max_x REAL NOT NULL, max_y REAL NOT NULL, max_z REAL NOT NULL,
  centroid_x REAL NOT NULL, centroid_y REAL NOT NULL, centroid_z REAL NOT NULL,
  points INTEGER NOT NULL,
  voxels INTEGER NOT NULL,
  mean_confidence REAL NOT NULL,
  PRIMARY KEY (session_id, instance)
);
CREATE INDEX label_instances_by_label ON label_instances (session_id, label);
CREATE TABLE instance_evidence (
  session_id TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  instance INTEGER NOT NULL,
  rank INTEGER NOT NULL,
  image INTEGER NOT NULL,
  image_path TEXT NOT NULL,
  stamp_s REAL NOT NULL,
  u_min INTEGER NOT NULL, v_min INTEGER NOT NULL, u_max INTEGER NOT NULL, v_max INTEGER NOT NULL,
  voxels INTEGER NOT NULL,
  mask_label INTEGER NOT NULL,
  mask_share REAL NOT NULL,
  mask_confidence REAL NOT NULL,
  PRIMARY KEY (session_id, instance, rank)
);
)sql",
    // 4: compartments of a deck (floor height) and the openings between them,
    // from the planning skeleton.
    R"sql(
CREATE TABLE deck_compartments (
  session_id TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  floor_z REAL NOT NULL,
  id INTEGER NOT NULL,
  area_m2 REAL NOT NULL,
  min_x REAL NOT NULL, min_y REAL NOT NULL, max_x REAL NOT NULL, max_y REAL NOT NULL,
  centroid_x REAL NOT NULL, centroid_y REAL NOT NULL,
  max_clearance REAL NOT NULL,
  PRIMARY KEY (session_id, floor_z, id)
);
CREATE TABLE deck_openings (
  session_id TEXT NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
  floor_z REAL NOT NULL,
  id INTEGER NOT NULL,
  x REAL NOT NULL, y REAL NOT NULL,
  width REAL NOT NULL,
  from_compartment INTEGER NOT NULL,
  to_compartment INTEGER NOT NULL,
  PRIMARY KEY (session_id, floor_z, id)
);
)sql",
    // 5: the ship's frame (frame spacing, decks, reference marks), its named
    // compartments, sessions registered to it, and its IHM: documents, items
    // and the links between items and what the scans observed.
    R"sql(
ALTER TABLE ships ADD COLUMN frame0_x_m REAL NOT NULL DEFAULT 0;
ALTER TABLE ships ADD COLUMN top_deck_height_m REAL NOT NULL DEFAULT 3;
CREATE TABLE ship_frame_spacing (
  ship_id INTEGER NOT NULL REFERENCES ships (id) ON DELETE CASCADE,
  first_frame INTEGER NOT NULL,
  spacing_m REAL NOT NULL CHECK (spacing_m > 0),
  PRIMARY KEY (ship_id, first_frame)
);
CREATE TABLE ship_decks (
  ship_id INTEGER NOT NULL REFERENCES ships (id) ON DELETE CASCADE,
  name TEXT NOT NULL,
  aliases TEXT NOT NULL DEFAULT '',  -- separated by '|'
  z_m REAL NOT NULL,
  PRIMARY KEY (ship_id, name)
);
CREATE TABLE ship_reference_points (
  ship_id INTEGER NOT NULL REFERENCES ships (id) ON DELETE CASCADE,
  name TEXT NOT NULL,
  x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
  PRIMARY KEY (ship_id, name)
);
CREATE TABLE ship_compartments (
  id INTEGER PRIMARY KEY,
  ship_id INTEGER NOT NULL REFERENCES ships (id) ON DELETE CASCADE,
  name TEXT NOT NULL,
  deck TEXT NOT NULL,
  outline TEXT NOT NULL,  -- "x y;x y;..." in the ship frame, m
  z_lo REAL NOT NULL, z_hi REAL NOT NULL,
  source TEXT NOT NULL CHECK (source IN ('drawing', 'planning')),
  UNIQUE (ship_id, name, deck)
);
CREATE TABLE session_registrations (
  session_id TEXT PRIMARY KEY REFERENCES sessions (id) ON DELETE CASCADE,
  t_ship_map TEXT NOT NULL,  -- the 3x4 matrix, row-major, 12 numbers
  method TEXT NOT NULL CHECK (method IN ('points', 'map')),
  reference_session TEXT NOT NULL DEFAULT '',
  points INTEGER NOT NULL,
  rms_m REAL NOT NULL, max_m REAL NOT NULL,
  registered_by TEXT NOT NULL,
  registered_at TEXT NOT NULL
);
CREATE TABLE ihm_documents (
  id INTEGER PRIMARY KEY,
  ship_id INTEGER NOT NULL REFERENCES ships (id) ON DELETE CASCADE,
  name TEXT NOT NULL,
  format TEXT NOT NULL CHECK (format IN ('csv', 'json')),
  sha256 TEXT NOT NULL,
  rows INTEGER NOT NULL,
  imported_by TEXT NOT NULL,
  imported_at TEXT NOT NULL
);
CREATE TABLE ihm_items (
  id INTEGER PRIMARY KEY,
  document_id INTEGER NOT NULL REFERENCES ihm_documents (id) ON DELETE CASCADE,
  row INTEGER NOT NULL,
  part TEXT NOT NULL,
  number TEXT NOT NULL,
  name TEXT NOT NULL,
  location TEXT NOT NULL,
  material_text TEXT NOT NULL,
  material TEXT NOT NULL,
  parts_where_used TEXT NOT NULL,
  quantity REAL,
  unit TEXT NOT NULL,
  status TEXT NOT NULL CHECK (status IN ('contained', 'pchm', 'removed')),
  source_document TEXT NOT NULL,
  source_page TEXT NOT NULL,
  remarks TEXT NOT NULL
);
CREATE INDEX ihm_items_by_document ON ihm_items (document_id);
CREATE TABLE ihm_links (
  id INTEGER PRIMARY KEY,
  item_id INTEGER NOT NULL REFERENCES ihm_items (id) ON DELETE CASCADE,
  kind TEXT NOT NULL CHECK (kind IN ('instance', 'hotspot', 'compartment', 'region')),
  session_id TEXT NOT NULL DEFAULT '',
  target INTEGER NOT NULL DEFAULT 0,  -- instance id, hotspot rank or compartment id
  species TEXT NOT NULL DEFAULT '',   -- hotspots
  min_x REAL NOT NULL DEFAULT 0, min_y REAL NOT NULL DEFAULT 0, min_z REAL NOT NULL DEFAULT 0,
  max_x REAL NOT NULL DEFAULT 0, max_y REAL NOT NULL DEFAULT 0, max_z REAL NOT NULL DEFAULT 0,
  method TEXT NOT NULL CHECK (method IN ('rule', 'hand')),
  rule TEXT NOT NULL DEFAULT '',
  state TEXT NOT NULL CHECK (state IN ('active', 'rejected')),
  linked_by TEXT NOT NULL,
  linked_at TEXT NOT NULL,
  note TEXT NOT NULL DEFAULT '',
  UNIQUE (item_id, kind, session_id, species, target, min_x, min_y, min_z, max_x, max_y, max_z)
);
CREATE INDEX ihm_links_by_session ON ihm_links (session_id);
)sql",
};
static_assert(std::size(kMigrations) == Catalog::kSchemaVersion);

JobRecord ReadJob(const Statement& s) {
  JobRecord j;
  j.id = s.Text(0);
  j.session_id = s.Text(1);
  j.kind = s.Text(2);
  // The schema allows only the states' names.
  j.state = ParseJobState(s.Text(3)).value_or(JobState::kFailed);
  j.stage = s.Text(4);
  j.fraction = s.Double(5);
  j.message = s.Text(6);
  j.error = s.Text(7);
  j.attempts = static_cast<uint32_t>(s.Int(8));
  j.options_json = s.Text(9);
  j.created_at = s.Text(10);
  j.updated_at = s.Text(11);
  return j;
}
constexpr const char* kJobColumns =
    "id, session_id, kind, state, stage, fraction, message, error, attempts, options_json, "
    "created_at, updated_at";

SessionRecord ReadSession(const Statement& s) {
  SessionRecord r;
  r.id = s.Text(0);
  r.ship = s.Text(1);
  r.name = s.Text(2);
  r.rig = s.Text(3);
  r.started = s.Text(4);
  r.state = ParseSessionState(s.Text(5)).value_or(SessionState::kFailed);
  r.frame_count = static_cast<uint32_t>(s.Int(6));
  r.raw_bytes = static_cast<uint64_t>(s.Int(7));
  r.created_at = s.Text(8);
  r.upload_id = s.Text(9);
  return r;
}
constexpr const char* kSessionSelect =
    "SELECT s.id, sh.name, s.name, s.rig, s.started, s.state, s.frame_count, s.raw_bytes, "
    "s.created_at, COALESCE(s.upload_id, '') FROM sessions s JOIN ships sh ON sh.id = s.ship_id ";

}  // namespace

std::string NowIso8601() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  const auto ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[96];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900,
                tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms));
  return buf;
}

Catalog::Catalog(std::unique_ptr<sqlite::Database> db) : db_(std::move(db)) {}
Catalog::~Catalog() = default;

Result<std::unique_ptr<Catalog>> Catalog::Open(const std::string& path) {
  Result<sqlite::Database> db = sqlite::Database::Open(path);
  if (!db.ok()) return db.status();
  std::unique_ptr<Catalog> catalog(
      new Catalog(std::make_unique<sqlite::Database>(std::move(db).value())));
  HAZMAP_RETURN_IF_ERROR(catalog->Migrate());
  return catalog;
}

Status Catalog::Migrate() {
  std::lock_guard lock(mu_);
  HAZMAP_RETURN_IF_ERROR(
      db_->Exec("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL)"));
  Result<std::string> v = db_->QueryText("SELECT version FROM schema_version");
  int version = 0;
  if (v.ok()) {
    version = std::stoi(*v);
  } else if (v.status().code() == StatusCode::kNotFound) {
    HAZMAP_RETURN_IF_ERROR(db_->Exec("INSERT INTO schema_version (version) VALUES (0)"));
  } else {
    return v.status();
  }
  if (version > kSchemaVersion) {
    return FailedPrecondition("catalog schema version " + std::to_string(version) +
                              " is newer than this hazmapd supports (" +
                              std::to_string(kSchemaVersion) + "); upgrade hazmapd");
  }
  for (int k = version; k < kSchemaVersion; ++k) {
    sqlite::Transaction tx(*db_);
    HAZMAP_RETURN_IF_ERROR(tx.begin_status());
    HAZMAP_RETURN_IF_ERROR(db_->Exec(kMigrations[k]));
    HAZMAP_RETURN_IF_ERROR(
        db_->Exec("UPDATE schema_version SET version = " + std::to_string(k + 1)));
    HAZMAP_RETURN_IF_ERROR(tx.Commit());
  }
  return Status::Ok();
}

Result<int> Catalog::SchemaVersion() {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_OR_RETURN(std::string v, db_->QueryText("SELECT version FROM schema_version"));
  return std::stoi(v);
}

Result<std::string> Catalog::IntegrityCheck() {
  std::lock_guard lock(mu_);
  return db_->QueryText("PRAGMA integrity_check");
}

Status Catalog::CreateUpload(const UploadRecord& upload) {
  std::lock_guard lock(mu_);
  sqlite::Transaction tx(*db_);
  HAZMAP_RETURN_IF_ERROR(tx.begin_status());
  const std::string now = NowIso8601();
  {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("INSERT INTO uploads (id, manifest_sha256, state, "
                                       "created_at, updated_at) VALUES (?, ?, 'open', ?, ?)"));
    HAZMAP_RETURN_IF_ERROR(
        s.Bind(1, upload.id).Bind(2, upload.manifest_sha256).Bind(3, now).Bind(4, now).Run());
  }
  HAZMAP_ASSIGN_STMT(f, db_->Prepare("INSERT INTO upload_files (upload_id, path, size_bytes, "
                                     "sha256, complete) VALUES (?, ?, ?, ?, 0)"));
  for (const UploadFileRecord& file : upload.files) {
    f.Reset();
    HAZMAP_RETURN_IF_ERROR(f.Bind(1, upload.id)
                               .Bind(2, file.path)
                               .Bind(3, static_cast<int64_t>(file.size_bytes))
                               .Bind(4, file.sha256)
                               .Run());
  }
  return tx.Commit();
}

Result<UploadRecord> Catalog::GetUpload(const std::string& id) {
  std::lock_guard lock(mu_);
  UploadRecord u;
  {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT id, manifest_sha256, state, error, created_at FROM "
                                       "uploads WHERE id = ?"));
    s.Bind(1, id);
    HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) return NotFound("no upload with id '" + id + "'");
    u.id = s.Text(0);
    u.manifest_sha256 = s.Text(1);
    u.state = s.Text(2);
    u.error = s.Text(3);
    u.created_at = s.Text(4);
  }
  HAZMAP_ASSIGN_STMT(f, db_->Prepare("SELECT path, size_bytes, sha256, complete FROM upload_files "
                                     "WHERE upload_id = ? ORDER BY path"));
  f.Bind(1, id);
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, f.Step());
    if (!row) break;
    u.files.push_back({f.Text(0), static_cast<uint64_t>(f.Int(1)), f.Text(2), f.Int(3) != 0});
  }
  return u;
}

Result<std::optional<UploadRecord>> Catalog::FindOpenUpload(const std::string& manifest_sha256) {
  std::string id;
  {
    std::lock_guard lock(mu_);
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT id FROM uploads WHERE manifest_sha256 = ? AND "
                                       "state = 'open'"));
    s.Bind(1, manifest_sha256);
    HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) return std::optional<UploadRecord>();
    id = s.Text(0);
  }
  Result<UploadRecord> u = GetUpload(id);
  if (!u.ok()) return u.status();
  return std::optional<UploadRecord>(std::move(u).value());
}

Result<std::pair<std::string, UploadFileRecord>> Catalog::GetUploadFile(const std::string& id,
                                                                        const std::string& path) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT u.state, f.size_bytes, f.sha256, f.complete FROM "
                                     "uploads u LEFT JOIN upload_files f ON f.upload_id = u.id "
                                     "AND f.path = ? WHERE u.id = ?"));
  s.Bind(1, path).Bind(2, id);
  HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return NotFound("no upload with id '" + id + "'");
  if (s.IsNull(1)) return InvalidArgument(path + ": not in the manifest of upload " + id);
  return std::pair{
      s.Text(0), UploadFileRecord{path, static_cast<uint64_t>(s.Int(1)), s.Text(2), s.Int(3) != 0}};
}

Status Catalog::SetUploadFileComplete(const std::string& id, const std::string& path,
                                      bool complete) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("UPDATE upload_files SET complete = ? WHERE upload_id = ? AND "
                                     "path = ?"));
  return s.Bind(1, int64_t{complete}).Bind(2, id).Bind(3, path).Run();
}

Status Catalog::FailUpload(const std::string& id, const std::string& error) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("UPDATE uploads SET state = 'failed', error = ?, updated_at = "
                                     "? WHERE id = ?"));
  return s.Bind(1, error).Bind(2, NowIso8601()).Bind(3, id).Run();
}

Status Catalog::CommitSession(const SessionRecord& session, const std::vector<FrameRecord>& frames,
                              const JobRecord& job) {
  std::lock_guard lock(mu_);
  sqlite::Transaction tx(*db_);
  HAZMAP_RETURN_IF_ERROR(tx.begin_status());
  const std::string now = NowIso8601();
  {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("INSERT OR IGNORE INTO ships (name) VALUES (?)"));
    HAZMAP_RETURN_IF_ERROR(s.Bind(1, session.ship).Run());
  }
  {
    HAZMAP_ASSIGN_STMT(
        s,
        db_->Prepare("INSERT INTO sessions (id, ship_id, name, rig, started, state, frame_count, "
                     "raw_bytes, created_at, upload_id) VALUES (?, (SELECT id FROM ships WHERE "
                     "name = ?), ?, ?, ?, ?, ?, ?, ?, ?)"));
    HAZMAP_RETURN_IF_ERROR(
        s.Bind(1, session.id)
            .Bind(2, session.ship)
            .Bind(3, session.name)
            .Bind(4, session.rig)
            .Bind(5, session.started)
            .Bind(6, StateName(session.state))
            .Bind(7, int64_t{session.frame_count})
            .Bind(8, static_cast<int64_t>(session.raw_bytes))
            .Bind(9, now)
            .BindOptional(10, session.upload_id.empty()
                                  ? std::optional<std::string>()
                                  : std::optional<std::string>(session.upload_id))
            .Run());
  }
  {
    HAZMAP_ASSIGN_STMT(f, db_->Prepare("INSERT INTO frames (session_id, idx, path, stamp_s) "
                                       "VALUES (?, ?, ?, ?)"));
    HAZMAP_ASSIGN_STMT(p, db_->Prepare("INSERT INTO poses (session_id, source, idx, stamp_s, x, y, "
                                       "z, qx, qy, qz, qw) VALUES (?, 'input', ?, ?, ?, ?, ?, ?, "
                                       "?, ?, ?)"));
    for (const FrameRecord& fr : frames) {
      f.Reset();
      HAZMAP_RETURN_IF_ERROR(f.Bind(1, session.id)
                                 .Bind(2, int64_t{fr.index})
                                 .Bind(3, fr.path)
                                 .Bind(4, fr.pose.stamp_s)
                                 .Run());
      const Eigen::Vector3d t = fr.pose.T_world_lidar.translation();
      const Eigen::Quaterniond q(fr.pose.T_world_lidar.rotation());
      p.Reset();
      HAZMAP_RETURN_IF_ERROR(p.Bind(1, session.id)
                                 .Bind(2, int64_t{fr.index})
                                 .Bind(3, fr.pose.stamp_s)
                                 .Bind(4, t.x())
                                 .Bind(5, t.y())
                                 .Bind(6, t.z())
                                 .Bind(7, q.x())
                                 .Bind(8, q.y())
                                 .Bind(9, q.z())
                                 .Bind(10, q.w())
                                 .Run());
    }
  }
  {
    HAZMAP_ASSIGN_STMT(
        s, db_->Prepare("INSERT INTO jobs (id, session_id, kind, state, stage, message, "
                        "options_json, created_at, updated_at) VALUES (?, ?, ?, 'queued', '', "
                        "'queued', ?, ?, ?)"));
    HAZMAP_RETURN_IF_ERROR(s.Bind(1, job.id)
                               .Bind(2, session.id)
                               .Bind(3, job.kind)
                               .Bind(4, job.options_json)
                               .Bind(5, now)
                               .Bind(6, now)
                               .Run());
  }
  if (!session.upload_id.empty()) {
    HAZMAP_ASSIGN_STMT(s, db_->Prepare("UPDATE uploads SET state = 'committed', updated_at = ? "
                                       "WHERE id = ?"));
    HAZMAP_RETURN_IF_ERROR(s.Bind(1, now).Bind(2, session.upload_id).Run());
  }
  return tx.Commit();
}

Result<std::vector<SessionRecord>> Catalog::ListSessions(const std::string& ship_filter) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare(std::string(kSessionSelect) +
                                     "WHERE (? = '' OR sh.name = ?) ORDER BY s.created_at, s.id"));
  s.Bind(1, ship_filter).Bind(2, ship_filter);
  std::vector<SessionRecord> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    out.push_back(ReadSession(s));
  }
  return out;
}

Result<SessionRecord> Catalog::GetSession(const std::string& id) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare(std::string(kSessionSelect) + "WHERE s.id = ?"));
  s.Bind(1, id);
  HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return NotFound("no session with id '" + id + "'");
  return ReadSession(s);
}

Status Catalog::SetSessionState(const std::string& id, SessionState state) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("UPDATE sessions SET state = ? WHERE id = ?"));
  return s.Bind(1, StateName(state)).Bind(2, id).Run();
}

Status Catalog::DeleteSession(const std::string& id) {
  std::lock_guard lock(mu_);
  sqlite::Transaction tx(*db_);
  HAZMAP_RETURN_IF_ERROR(tx.begin_status());
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("DELETE FROM sessions WHERE id = ?"));
  HAZMAP_RETURN_IF_ERROR(s.Bind(1, id).Run());
  if (db_->Changes() == 0) return NotFound("no session with id '" + id + "'");
  // IHM links name sessions without a foreign key (compartment links have none).
  HAZMAP_ASSIGN_STMT(l, db_->Prepare("DELETE FROM ihm_links WHERE session_id = ?"));
  HAZMAP_RETURN_IF_ERROR(l.Bind(1, id).Run());
  return tx.Commit();
}

Result<std::vector<FrameRecord>> Catalog::ListFrames(const std::string& session_id) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(
      s, db_->Prepare("SELECT f.idx, f.path, p.stamp_s, p.x, p.y, p.z, p.qx, p.qy, p.qz, p.qw "
                      "FROM frames f JOIN poses p ON p.session_id = f.session_id AND p.idx = f.idx "
                      "AND p.source = 'input' WHERE f.session_id = ? ORDER BY f.idx"));
  s.Bind(1, session_id);
  std::vector<FrameRecord> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    FrameRecord f;
    f.index = static_cast<uint32_t>(s.Int(0));
    f.path = s.Text(1);
    f.pose.stamp_s = s.Double(2);
    f.pose.T_world_lidar = Eigen::Translation3d(s.Double(3), s.Double(4), s.Double(5)) *
                           Eigen::Quaterniond(s.Double(9), s.Double(6), s.Double(7), s.Double(8));
    out.push_back(std::move(f));
  }
  return out;
}

Result<JobRecord> Catalog::GetJob(const std::string& id) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(
      s, db_->Prepare(std::string("SELECT ") + kJobColumns + " FROM jobs WHERE id = ?"));
  s.Bind(1, id);
  HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return NotFound("no job with id '" + id + "'");
  return ReadJob(s);
}

Result<std::optional<JobRecord>> Catalog::LatestJob(const std::string& session_id) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare(std::string("SELECT ") + kJobColumns +
                                     " FROM jobs WHERE session_id = ? ORDER BY created_at DESC, "
                                     "rowid DESC LIMIT 1"));
  s.Bind(1, session_id);
  HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return std::optional<JobRecord>();
  return std::optional<JobRecord>(ReadJob(s));
}

Result<std::vector<JobRecord>> Catalog::ListJobs(JobState state) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare(std::string("SELECT ") + kJobColumns +
                                     " FROM jobs WHERE state = ? ORDER BY created_at, rowid"));
  s.Bind(1, StateName(state));
  std::vector<JobRecord> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    out.push_back(ReadJob(s));
  }
  return out;
}

Result<int64_t> Catalog::CountJobs(JobState state) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT COUNT(*) FROM jobs WHERE state = ?"));
  s.Bind(1, StateName(state));
  Result<bool> row = s.Step();
  if (!row.ok()) return row.status();
  return s.Int(0);
}

Status Catalog::UpdateJob(const JobRecord& job) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("UPDATE jobs SET state = ?, stage = ?, fraction = ?, message "
                                     "= ?, error = ?, attempts = ?, updated_at = ? WHERE id = ?"));
  HAZMAP_RETURN_IF_ERROR(s.Bind(1, StateName(job.state))
                             .Bind(2, job.stage)
                             .Bind(3, job.fraction)
                             .Bind(4, job.message)
                             .Bind(5, job.error)
                             .Bind(6, int64_t{job.attempts})
                             .Bind(7, NowIso8601())
                             .Bind(8, job.id)
                             .Run());
  if (db_->Changes() == 0) return NotFound("no job with id '" + job.id + "'");
  return Status::Ok();
}

Status Catalog::PutMap(const MapRecord& m) {
  std::lock_guard lock(mu_);
  std::string attributes;
  for (const std::string& a : m.attributes) attributes += (attributes.empty() ? "" : ",") + a;
  HAZMAP_ASSIGN_STMT(
      s, db_->Prepare("INSERT OR REPLACE INTO maps (session_id, point_count, voxel_size_m, min_x, "
                      "min_y, min_z, max_x, max_y, max_z, attributes, file, created_at) VALUES "
                      "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
  return s.Bind(1, m.session_id)
      .Bind(2, static_cast<int64_t>(m.point_count))
      .Bind(3, m.voxel_size_m)
      .Bind(4, m.bounds_min_m.x())
      .Bind(5, m.bounds_min_m.y())
      .Bind(6, m.bounds_min_m.z())
      .Bind(7, m.bounds_max_m.x())
      .Bind(8, m.bounds_max_m.y())
      .Bind(9, m.bounds_max_m.z())
      .Bind(10, attributes)
      .Bind(11, m.file)
      .Bind(12, NowIso8601())
      .Run();
}

Result<std::optional<MapRecord>> Catalog::GetMap(const std::string& session_id) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT point_count, voxel_size_m, min_x, min_y, min_z, "
                                     "max_x, max_y, max_z, attributes, file, created_at FROM maps "
                                     "WHERE session_id = ?"));
  s.Bind(1, session_id);
  HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return std::optional<MapRecord>();
  MapRecord m;
  m.session_id = session_id;
  m.point_count = static_cast<uint64_t>(s.Int(0));
  m.voxel_size_m = s.Double(1);
  m.bounds_min_m = {s.Double(2), s.Double(3), s.Double(4)};
  m.bounds_max_m = {s.Double(5), s.Double(6), s.Double(7)};
  std::stringstream attrs(s.Text(8));
  for (std::string a; std::getline(attrs, a, ',');) {
    if (!a.empty()) m.attributes.push_back(a);
  }
  m.file = s.Text(9);
  m.created_at = s.Text(10);
  return std::optional<MapRecord>(std::move(m));
}

}  // namespace hazmap::storage

namespace hazmap::storage {

Status Catalog::PutGasHotspots(const std::string& session_id,
                               const std::vector<gas::GasHotspot>& hotspots) {
  std::lock_guard lock(mu_);
  sqlite::Transaction tx(*db_);
  HAZMAP_RETURN_IF_ERROR(tx.begin_status());
  {
    HAZMAP_ASSIGN_STMT(d, db_->Prepare("DELETE FROM gas_hotspots WHERE session_id = ?"));
    HAZMAP_RETURN_IF_ERROR(d.Bind(1, session_id).Run());
  }
  HAZMAP_ASSIGN_STMT(
      s, db_->Prepare("INSERT INTO gas_hotspots VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, "
                      "?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
  std::map<std::string, int> rank;
  for (const gas::GasHotspot& h : hotspots) {
    s.Reset();
    std::string readings;
    for (uint32_t r : h.readings) readings += (readings.empty() ? "" : ",") + std::to_string(r);
    int k = 1;
    const auto bind = [&](const auto& v) { s.Bind(k++, v); };
    const auto bind3 = [&](const Eigen::Vector3d& v) {
      for (int i = 0; i < 3; ++i) bind(v[i]);
    };
    bind(session_id);
    bind(h.species);
    bind(int64_t(rank[h.species]++));
    bind(h.threshold);
    bind(h.peak_value);
    bind(h.mean_value);
    bind3(h.peak_cell_m);
    bind3(h.source_m);
    bind(h.source_uncertainty_m);
    bind(h.source_value);
    bind3(h.centroid_m);
    bind3(h.lo_m);
    bind3(h.hi_m);
    bind(h.volume_m3);
    bind(int64_t(h.cell_count));
    bind(readings);
    HAZMAP_RETURN_IF_ERROR(s.Bind(k++, h.confidence).Run());
  }
  return tx.Commit();
}

Result<std::vector<gas::GasHotspot>> Catalog::ListGasHotspots(const std::string& session_id,
                                                              const std::string& species) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT * FROM gas_hotspots WHERE session_id = ? AND (? = '' "
                                     "OR species = ?) ORDER BY species, rank"));
  s.Bind(1, session_id).Bind(2, species).Bind(3, species);
  std::vector<gas::GasHotspot> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    gas::GasHotspot h;
    int k = 1;
    const auto vec = [&] {
      const Eigen::Vector3d v(s.Double(k), s.Double(k + 1), s.Double(k + 2));
      k += 3;
      return v;
    };
    h.species = s.Text(k++);
    ++k;  // rank
    h.threshold = s.Double(k++);
    h.peak_value = s.Double(k++);
    h.mean_value = s.Double(k++);
    h.peak_cell_m = vec();
    h.source_m = vec();
    h.source_uncertainty_m = s.Double(k++);
    h.source_value = s.Double(k++);
    h.centroid_m = vec();
    h.lo_m = vec();
    h.hi_m = vec();
    h.volume_m3 = s.Double(k++);
    h.cell_count = uint32_t(s.Int(k++));
    std::stringstream readings(s.Text(k++));
    for (std::string r; std::getline(readings, r, ',');)
      h.readings.push_back(uint32_t(std::stoul(r)));
    h.confidence = s.Double(k++);
    out.push_back(std::move(h));
  }
  return out;
}

Status Catalog::PutLabelInstances(const std::string& session_id,
                                  const std::vector<InstanceRecord>& instances,
                                  const std::vector<std::vector<fusion::ImageEvidence>>& evidence) {
  if (!evidence.empty() && evidence.size() != instances.size())
    return InvalidArgument("evidence lists do not match the instances");
  std::lock_guard lock(mu_);
  sqlite::Transaction tx(*db_);
  HAZMAP_RETURN_IF_ERROR(tx.begin_status());
  for (const char* table : {"label_instances", "instance_evidence"}) {
    HAZMAP_ASSIGN_STMT(d,
                       db_->Prepare(std::string("DELETE FROM ") + table + " WHERE session_id = ?"));
    HAZMAP_RETURN_IF_ERROR(d.Bind(1, session_id).Run());
  }
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("INSERT INTO label_instances VALUES (?, ?, ?, ?, ?, ?, ?, ?, "
                                     "?, ?, ?, ?, ?, ?, ?, ?)"));
  HAZMAP_ASSIGN_STMT(e,
                     db_->Prepare("INSERT INTO instance_evidence VALUES (?, ?, ?, ?, ?, ?, ?, ?, "
                                  "?, ?, ?, ?, ?, ?)"));
  for (size_t n = 0; n < instances.size(); ++n) {
    const fusion::LabelInstance& in = instances[n].instance;
    s.Reset();
    int k = 1;
    const auto bind = [&](const auto& v) { s.Bind(k++, v); };
    const auto bind3 = [&](const Eigen::Vector3d& v) {
      for (int i = 0; i < 3; ++i) bind(v[i]);
    };
    bind(session_id);
    bind(int64_t(in.id));
    bind(int64_t(in.label));
    bind(instances[n].class_name);
    bind3(in.bounds_m.min_m);
    bind3(in.bounds_m.max_m);
    bind3(in.centroid_m);
    bind(int64_t(in.points));
    bind(int64_t(in.voxels));
    HAZMAP_RETURN_IF_ERROR(s.Bind(k++, double(in.mean_confidence)).Run());
    if (evidence.empty()) continue;
    for (size_t r = 0; r < evidence[n].size(); ++r) {
      const fusion::ImageEvidence& v = evidence[n][r];
      e.Reset();
      int j = 1;
      const auto ebind = [&](const auto& x) { e.Bind(j++, x); };
      ebind(session_id);
      ebind(int64_t(in.id));
      ebind(int64_t(r));
      ebind(int64_t(v.image));
      ebind(v.image_path);
      ebind(v.stamp_s);
      for (int px : {v.u_min, v.v_min, v.u_max, v.v_max}) ebind(int64_t(px));
      ebind(int64_t(v.voxels));
      ebind(int64_t(v.mask_label));
      ebind(double(v.mask_share));
      HAZMAP_RETURN_IF_ERROR(e.Bind(j++, double(v.mask_confidence)).Run());
    }
  }
  return tx.Commit();
}

Result<std::vector<InstanceRecord>> Catalog::ListLabelInstances(const std::string& session_id,
                                                                uint16_t label) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT * FROM label_instances WHERE session_id = ? AND "
                                     "(? = 0 OR label = ?) ORDER BY instance"));
  s.Bind(1, session_id);
  s.Bind(2, int64_t(label));
  s.Bind(3, int64_t(label));
  std::vector<InstanceRecord> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    InstanceRecord r;
    int k = 1;
    const auto vec = [&] {
      const Eigen::Vector3d v(s.Double(k), s.Double(k + 1), s.Double(k + 2));
      k += 3;
      return v;
    };
    r.instance.id = uint32_t(s.Int(k++));
    r.instance.label = uint16_t(s.Int(k++));
    r.class_name = s.Text(k++);
    r.instance.bounds_m.min_m = vec();
    r.instance.bounds_m.max_m = vec();
    r.instance.centroid_m = vec();
    r.instance.points = uint64_t(s.Int(k++));
    r.instance.voxels = uint32_t(s.Int(k++));
    r.instance.mean_confidence = float(s.Double(k++));
    out.push_back(std::move(r));
  }
  return out;
}

Status Catalog::PutDeck(const std::string& session_id, double floor_z_m,
                        const planning::DeckCompartments& deck) {
  std::lock_guard lock(mu_);
  sqlite::Transaction tx(*db_);
  HAZMAP_RETURN_IF_ERROR(tx.begin_status());
  for (const char* table : {"deck_compartments", "deck_openings"}) {
    HAZMAP_ASSIGN_STMT(d, db_->Prepare(std::string("DELETE FROM ") + table +
                                       " WHERE session_id = ? AND floor_z = ?"));
    HAZMAP_RETURN_IF_ERROR(d.Bind(1, session_id).Bind(2, floor_z_m).Run());
  }
  HAZMAP_ASSIGN_STMT(c, db_->Prepare("INSERT INTO deck_compartments VALUES (?, ?, ?, ?, ?, ?, ?, "
                                     "?, ?, ?, ?)"));
  for (const planning::DeckCompartment& r : deck.compartments) {
    c.Reset();
    int k = 1;
    const auto bind = [&](const auto& v) { c.Bind(k++, v); };
    bind(session_id);
    bind(floor_z_m);
    bind(int64_t(r.id));
    bind(r.area_m2);
    bind(r.lo_m.x());
    bind(r.lo_m.y());
    bind(r.hi_m.x());
    bind(r.hi_m.y());
    bind(r.centroid_m.x());
    bind(r.centroid_m.y());
    HAZMAP_RETURN_IF_ERROR(c.Bind(k++, r.max_clearance_m).Run());
  }
  HAZMAP_ASSIGN_STMT(o, db_->Prepare("INSERT INTO deck_openings VALUES (?, ?, ?, ?, ?, ?, ?, ?)"));
  for (const planning::DeckOpening& r : deck.openings) {
    o.Reset();
    int k = 1;
    const auto bind = [&](const auto& v) { o.Bind(k++, v); };
    bind(session_id);
    bind(floor_z_m);
    bind(int64_t(r.id));
    bind(r.xy_m.x());
    bind(r.xy_m.y());
    bind(r.width_m);
    bind(int64_t(r.from));
    HAZMAP_RETURN_IF_ERROR(o.Bind(k++, int64_t(r.to)).Run());
  }
  return tx.Commit();
}

Result<std::vector<DeckRecord>> Catalog::ListDecks(const std::string& session_id) {
  std::lock_guard lock(mu_);
  std::map<double, DeckRecord> decks;
  HAZMAP_ASSIGN_STMT(c, db_->Prepare("SELECT * FROM deck_compartments WHERE session_id = ? "
                                     "ORDER BY floor_z, id"));
  c.Bind(1, session_id);
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, c.Step());
    if (!row) break;
    DeckRecord& d = decks[c.Double(1)];
    d.floor_z_m = c.Double(1);
    planning::DeckCompartment r;
    r.id = uint32_t(c.Int(2));
    r.area_m2 = c.Double(3);
    r.lo_m = {c.Double(4), c.Double(5)};
    r.hi_m = {c.Double(6), c.Double(7)};
    r.centroid_m = {c.Double(8), c.Double(9)};
    r.max_clearance_m = c.Double(10);
    d.deck.compartments.push_back(r);
  }
  HAZMAP_ASSIGN_STMT(o, db_->Prepare("SELECT * FROM deck_openings WHERE session_id = ? "
                                     "ORDER BY floor_z, id"));
  o.Bind(1, session_id);
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, o.Step());
    if (!row) break;
    DeckRecord& d = decks[o.Double(1)];
    d.floor_z_m = o.Double(1);
    planning::DeckOpening r;
    r.id = uint32_t(o.Int(2));
    r.xy_m = {o.Double(3), o.Double(4)};
    r.width_m = o.Double(5);
    r.from = uint32_t(o.Int(6));
    r.to = uint32_t(o.Int(7));
    d.deck.openings.push_back(r);
  }
  std::vector<DeckRecord> out;
  for (auto& [z, d] : decks) out.push_back(std::move(d));
  return out;
}

Result<std::vector<fusion::ImageEvidence>> Catalog::ListInstanceEvidence(
    const std::string& session_id, uint32_t instance) {
  std::lock_guard lock(mu_);
  HAZMAP_ASSIGN_STMT(s, db_->Prepare("SELECT * FROM instance_evidence WHERE session_id = ? AND "
                                     "instance = ? ORDER BY rank"));
  s.Bind(1, session_id);
  s.Bind(2, int64_t(instance));
  std::vector<fusion::ImageEvidence> out;
  while (true) {
    HAZMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    fusion::ImageEvidence v;
    int k = 3;  // after session_id, instance, rank
    v.image = int32_t(s.Int(k++));
    v.image_path = s.Text(k++);
    v.stamp_s = s.Double(k++);
    v.u_min = int(s.Int(k++));
    v.v_min = int(s.Int(k++));
    v.u_max = int(s.Int(k++));
    v.v_max = int(s.Int(k++));
    v.voxels = uint32_t(s.Int(k++));
    v.mask_label = uint16_t(s.Int(k++));
    v.mask_share = float(s.Double(k++));
    v.mask_confidence = float(s.Double(k++));
    out.push_back(std::move(v));
  }
  return out;
}

}  // namespace hazmap::storage
