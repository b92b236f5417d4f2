// The SQLite catalog: ships, sessions, uploads and their files, jobs, frames,
// poses, maps and gas hotspots. One connection, serialised by a mutex; every multi-row change
// is one transaction. The schema is versioned and migrated on Open.
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "processing/core/status.h"
#include "processing/core/types.h"
#include "processing/fusion/label_map.h"
#include "processing/gas/gas_map.h"
#include "processing/ihm/ihm_item.h"
#include "processing/ihm/ship_frame.h"
#include "processing/planning/compartments.h"
#include "storage/states.h"

namespace hazmap::sqlite {
class Database;
}

namespace hazmap::storage {

struct UploadFileRecord {
  std::string path;
  uint64_t size_bytes = 0;
  std::string sha256;
  bool complete = false;
};

struct UploadRecord {
  std::string id;
  std::string manifest_sha256;
  std::string state;  // open | committed | failed
  std::string error;
  std::string created_at;
  std::vector<UploadFileRecord> files;
};

struct SessionRecord {
  std::string id;
  std::string ship;
  std::string name;
  std::string rig;
  std::string started;
  SessionState state = SessionState::kProcessing;
  uint32_t frame_count = 0;
  uint64_t raw_bytes = 0;
  std::string created_at;
  std::string upload_id;
};

struct FrameRecord {
  uint32_t index = 0;
  std::string path;  // relative to the session's raw directory
  StampedPose pose;  // the pose as uploaded
};

struct JobRecord {
  std::string id;
  std::string session_id;
  std::string kind;  // process
  JobState state = JobState::kQueued;
  std::string stage;
  double fraction = 0;
  std::string message;
  std::string error;
  uint32_t attempts = 0;
  std::string options_json;
  std::string created_at;
  std::string updated_at;
};

// A deck's compartments and openings (cell_compartment is not stored).
struct DeckRecord {
  double floor_z_m = 0;
  planning::DeckCompartments deck;
};

struct InstanceRecord {
  fusion::LabelInstance instance;
  std::string class_name;
};

struct MapRecord {
  std::string session_id;
  uint64_t point_count = 0;
  double voxel_size_m = 0;
  Eigen::Vector3d bounds_min_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d bounds_max_m = Eigen::Vector3d::Zero();
  std::vector<std::string> attributes;
  std::string file;  // relative to the session directory
  std::string created_at;
};

// A session's map frame in its ship's frame, and how that was found.
struct RegistrationRecord {
  std::string session_id;
  Eigen::Isometry3d T_ship_map = Eigen::Isometry3d::Identity();
  std::string method;             // points | map
  std::string reference_session;  // method map: the session aligned to
  uint32_t points = 0;            // reference points, or matched map points
  double rms_m = 0, max_m = 0;
  std::string registered_by, registered_at;
};

struct IhmDocumentRecord {
  int64_t id = 0;
  std::string name, format, sha256;  // format csv | json
  uint64_t rows = 0, items = 0;
  std::string imported_by, imported_at;
};

// An IHM item tied to what was observed (instance, gas hotspot) or to a place
// (compartment, region in the ship frame), by a rule or by hand.
struct IhmLinkRecord {
  int64_t id = 0, item_id = 0;
  std::string kind;        // instance | hotspot | compartment | region
  std::string session_id;  // instance, hotspot
  int64_t target = 0;      // instance id, hotspot rank, compartment id
  std::string species;     // hotspot
  AxisAlignedBox region_ship_m{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  std::string method;  // rule | hand
  std::string rule;    // the rule that made it: "asbestos~insulation"
  LinkState state = LinkState::kActive;
  std::string linked_by, linked_at, note;
};

class Catalog {
 public:
  // Opens or creates the catalog (":memory:" for tests) and migrates it to
  // kSchemaVersion. Fails on a catalog newer than this build.
  static Result<std::unique_ptr<Catalog>> Open(const std::string& path);
  static constexpr int kSchemaVersion = 5;
  ~Catalog();

  Result<int> SchemaVersion();
  // PRAGMA integrity_check's answer ("ok" when healthy).
  Result<std::string> IntegrityCheck();

  // Uploads.
  Status CreateUpload(const UploadRecord& upload);
  Result<std::optional<UploadRecord>> FindOpenUpload(const std::string& manifest_sha256);
  Result<UploadRecord> GetUpload(const std::string& id);
  // One file of an upload, with the upload's state; NOT_FOUND for an unknown
  // upload or a path outside its manifest.
  Result<std::pair<std::string, UploadFileRecord>> GetUploadFile(const std::string& id,
                                                                 const std::string& path);
  Status SetUploadFileComplete(const std::string& id, const std::string& path, bool complete);
  Status FailUpload(const std::string& id, const std::string& error);

  // Registers a committed session with its frames and first job, and marks its
  // upload committed, in one transaction.
  Status CommitSession(const SessionRecord& session, const std::vector<FrameRecord>& frames,
                       const JobRecord& job);
  Result<std::vector<SessionRecord>> ListSessions(const std::string& ship_filter);
  Result<SessionRecord> GetSession(const std::string& id);
  Status SetSessionState(const std::string& id, SessionState state);
  // Deletes the session and everything that references it.
  Status DeleteSession(const std::string& id);
  Result<std::vector<FrameRecord>> ListFrames(const std::string& session_id);

  // Jobs.
  Result<JobRecord> GetJob(const std::string& id);
  Result<std::optional<JobRecord>> LatestJob(const std::string& session_id);
  Result<std::vector<JobRecord>> ListJobs(JobState state);
  Result<int64_t> CountJobs(JobState state);
  // Writes state, stage, fraction, message, error and attempts of `job`.
  Status UpdateJob(const JobRecord& job);

  // Maps.
  Status PutMap(const MapRecord& map);
  Result<std::optional<MapRecord>> GetMap(const std::string& session_id);

  // Gas hotspots: replaces the session's rows; lists them by species, hottest
  // first (species "" for all).
  Status PutGasHotspots(const std::string& session_id,
                        const std::vector<gas::GasHotspot>& hotspots);
  Result<std::vector<gas::GasHotspot>> ListGasHotspots(const std::string& session_id,
                                                       const std::string& species);

  // Label instances with their class names and evidence images: replaces the
  // session's rows. `evidence` is empty or one list per instance.
  Status PutLabelInstances(const std::string& session_id,
                           const std::vector<InstanceRecord>& instances,
                           const std::vector<std::vector<fusion::ImageEvidence>>& evidence);
  // label 0 = every class; ordered by id.
  Result<std::vector<InstanceRecord>> ListLabelInstances(const std::string& session_id,
                                                         uint16_t label);
  // Replaces the compartments and openings of the session's deck at floor_z_m.
  Status PutDeck(const std::string& session_id, double floor_z_m,
                 const planning::DeckCompartments& deck);
  // Every deck stored, by floor height.
  Result<std::vector<DeckRecord>> ListDecks(const std::string& session_id);
  // Ship frames and the IHM (storage/catalog_ihm.cpp).
  // Creates the ship if needed; replaces its frame spacing, decks, reference
  // points and drawn compartments (compartments keep their ids by name and deck).
  Status PutShipDefinition(const ihm::ShipDefinition& ship);
  // nullopt when the ship is unknown or has no frame defined.
  Result<std::optional<ihm::ShipDefinition>> GetShipDefinition(const std::string& ship);
  // Adds or replaces (by name and deck) one compartment; returns it with its id.
  Result<ihm::ShipCompartment> PutCompartment(const std::string& ship,
                                              ihm::ShipCompartment compartment);
  Status PutRegistration(const RegistrationRecord& registration);
  Result<std::optional<RegistrationRecord>> GetRegistration(const std::string& session_id);
  // The document and its items in one transaction; returns the document id.
  Result<int64_t> AddIhmDocument(const std::string& ship, const IhmDocumentRecord& document,
                                 const std::vector<ihm::IhmItem>& items);
  Result<std::vector<IhmDocumentRecord>> ListIhmDocuments(const std::string& ship);
  // By document, then row.
  Result<std::vector<ihm::IhmItem>> ListIhmItems(const std::string& ship);
  // keep_existing: a link already there (even rejected) stays as it is, and 0
  // is returned; otherwise it is replaced. Returns the link's id.
  Result<int64_t> PutLink(const IhmLinkRecord& link, bool keep_existing);
  Result<std::vector<IhmLinkRecord>> ListLinks(const std::string& ship);
  // NOT_FOUND for an unknown link.
  Status SetLinkState(int64_t link_id, LinkState state, const std::string& by,
                      const std::string& note);

  // Best first.
  Result<std::vector<fusion::ImageEvidence>> ListInstanceEvidence(const std::string& session_id,
                                                                  uint32_t instance);

 private:
  explicit Catalog(std::unique_ptr<sqlite::Database> db);
  Status Migrate();

  std::mutex mu_;
  std::unique_ptr<sqlite::Database> db_;
};

// Current UTC time, ISO-8601 with milliseconds.
std::string NowIso8601();

}  // namespace hazmap::storage
