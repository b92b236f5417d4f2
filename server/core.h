// hazmapd's core: uploads, sessions, jobs and map queries over the data
// directory and catalog. Knows nothing of gRPC; server/services.cpp translates.
#pragma once

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "ingest/ihm_file.h"
#include "pipeline/deck_planning.h"
#include "pipeline/evidence.h"
#include "pipeline/gas_mapping.h"
#include "pipeline/label_layer.h"
#include "pipeline/process_session.h"
#include "pipeline/visible_points.h"
#include "processing/core/region.h"
#include "processing/fusion/label_index.h"
#include "processing/ihm/ihm_location.h"
#include "processing/planning/collision.h"
#include "processing/planning/path_planner.h"
#include "processing/reconstruction/refine.h"
#include "server/job_queue.h"
#include "storage/catalog.h"
#include "storage/files.h"
#include "storage/point_grid.h"

namespace hazmap::server {

struct CoreOptions {
  std::filesystem::path data_dir;
  uint64_t max_upload_bytes = uint64_t{256} << 30;  // one session, all files
  uint64_t max_manifest_files = 1'000'000;
  uint64_t max_result_points = 50'000'000;    // PointsInRegion limit
  uint64_t max_gas_samples = 1'000'000;       // SampleGas points per call
  uint64_t max_label_voxels = 1'000'000;      // LabelsInRegion voxels listed per call
  uint64_t max_evidence_voxels = 200'000;     // Evidence: target voxels considered
  uint64_t max_trajectory_samples = 100'000;  // CheckTrajectory poses per call
  size_t deck_cache_size = 8;                 // deck plans kept in memory
  size_t map_cache_size = 4;                  // open session maps kept in memory
  double link_margin_m = 0.15;                // observations this near an item's place are in it
  double gas_link_margin_m = 0.5;             // the same for gas sources (their fit is looser)
  uint64_t min_link_points = 30;              // smaller instances are label noise to the rules
  uint64_t min_unlisted_points = 200;         // smaller instances are not reported as unlisted
  uint64_t min_scanned_points = 200;          // a place with fewer map points was not scanned
  size_t queue_capacity = 64;                 // jobs waiting
  int workers = 1;                            // processing threads
  pipeline::ProcessOptions process;           // defaults for new jobs
};

struct UploadState {
  storage::UploadRecord record;
  std::vector<uint64_t> received_bytes;  // parallel to record.files
  bool resumed = false;
};

struct CommitResult {
  std::string session_id;
  std::string job_id;
};

struct SessionView {
  storage::SessionRecord session;
  std::optional<storage::JobRecord> job;
  std::optional<storage::MapRecord> map;
  std::vector<std::string> map_stages;  // from the map directory's map.json
};

struct PointsQuery {
  std::shared_ptr<const storage::PointGrid> grid;
  uint64_t total_points = 0;  // in the region
  uint64_t send_points = 0;   // after the client's maximum
  bool truncated = false;
};

struct VisibleQuery {
  std::shared_ptr<const storage::PointGrid> grid;
  pipeline::PoseVolume pose;
};

struct GasQuery {
  std::shared_ptr<const pipeline::GasLayer> layer;
  std::vector<const pipeline::SpeciesLayer*> species;  // asked for, in layer
  std::vector<gas::GasHotspot> hotspots;               // of those species, hottest first each
};

struct GasSamples {
  std::string species, unit;
  std::vector<float> mean, variance, confidence;  // one per point
};

// A session's label layer as queries use it, cached beside its map.
struct LabelLayerView {
  std::shared_ptr<const fusion::LabelIndex> index;
  std::vector<ingest::SurfaceClass> classes;
  std::vector<pipeline::ClassTotals> totals;
  std::optional<pipeline::SessionCameras> cameras;  // when the raw session has them
  Status cameras_status;                            // why not, otherwise
  std::string ClassName(uint16_t label) const { return pipeline::ClassName(classes, label); }
};

struct LabelsAnswer {
  std::shared_ptr<const LabelLayerView> layer;
  fusion::LabelQueryResult result;
};

// Exactly one of instance, point_m or region.
struct EvidenceTarget {
  std::optional<uint32_t> instance;
  std::optional<Eigen::Vector3d> point_m;
  double radius_m = 0.1;
  std::optional<Region> region;
};

struct EvidenceAnswer {
  std::shared_ptr<const LabelLayerView> layer;
  std::vector<uint32_t> instances;  // ids
  std::vector<fusion::ImageEvidence> images;
  uint64_t target_voxels = 0;
};

// A deck's plan as planning queries use it, cached beside the session's map.
struct DeckView {
  pipeline::DeckPlan plan;
  planning::ClearanceMap clearance;  // over plan.grid (a DeckView is never copied)
};

// A planned cut: a polyline on a surface, what must stay clear around it.
struct CutPlan {
  std::vector<Eigen::Vector3d> polyline_m;  // >= 2 points
  double margin_m = 0.3;                    // hazards and gas this near count
  // The tool stands off the surface towards tool_side (unit, world) by
  // tool_offset_m; structure nearer its centre than tool_radius_m is in the way.
  Eigen::Vector3d tool_side = Eigen::Vector3d::UnitZ();
  double tool_offset_m = 0.15;
  double tool_radius_m = 0.1;
  // Classes whose presence within the margin stops the cut (names or ids);
  // empty = the usual suspects of an IHM: insulation, gaskets and flanges,
  // coatings, cable trays, electrical panels (asbestos, PCB, heavy metals).
  std::vector<std::string> hazard_classes;
  double gas_limit = 0;  // mean concentration along the cut that stops it; 0 = none
  double sample_step_m = 0.05;
};

struct CutReport {
  std::shared_ptr<const LabelLayerView> layer;  // null when the session has no label layer
  std::vector<fusion::LabelCount> classes;      // within the margin
  std::vector<fusion::LabelCount> instances;    // within the margin, voxels summed per segment
  std::vector<uint16_t> hazard_labels;          // the hazard classes asked, resolved
  std::vector<GasSamples> gas;                  // along the cut, per sample
  std::vector<Eigen::Vector3d> samples_m;       // the cut's sample points
  std::vector<double> tool_clearance_m;         // per sample
  double length_m = 0;
  double min_tool_clearance_m = INFINITY;
  bool go = true;
  std::vector<std::string> reasons;  // why not, in words
};

// IHM linking (server/core_ihm.cpp).
struct RegisterOptions {
  // Picked in the session's map (map_m); ship_m given, or taken from the
  // ship's reference point of the same name.
  std::vector<ihm::ReferencePoint> points;
  // Align the map to this registered session's map instead; the points, if
  // any, give the first guess (else the two maps' frames are taken as close).
  std::string reference_session;
  ihm::PointRegistrationOptions fit;
  reconstruction::MapAlignmentOptions alignment;
};

struct IhmImport {
  int64_t document_id = 0;  // 0: nothing imported
  uint64_t rows = 0, imported = 0;
  uint64_t unresolved = 0;  // imported items whose location has no place
  std::vector<ingest::IhmRowError> errors;
};

// Something a scan saw, in the ship frame.
struct Observation {
  std::string kind;  // instance | hotspot
  std::string session_id;
  uint32_t instance = 0;  // instance
  std::string class_name;
  uint64_t points = 0;
  float confidence = 0;
  std::string species;  // hotspot
  uint32_t rank = 0;    // hotspot: hottest first within its species
  double peak_value = 0;
  Eigen::Vector3d position_ship_m = Eigen::Vector3d::Zero();  // centroid, or the gas source
  AxisAlignedBox bounds_ship_m{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  int compartment = -1;                       // into the ship's compartments
  std::string where;                          // as an IHM would write it
  std::vector<fusion::ImageEvidence> images;  // best first
};

struct ItemAnswer {
  ihm::IhmItem item;
  ihm::ResolvedLocation location;  // a hand link to a compartment or region overrides the text
  std::vector<storage::IhmLinkRecord> links;
  std::vector<Observation> evidence;  // what its active instance and hotspot links point at
  bool scanned = false;               // a registered session's map has points in the place
};

struct HazardQuery {
  std::string ship;
  std::string compartment, deck;  // names; "" = any
  std::optional<double> frame_lo, frame_hi;
  std::vector<std::string> materials;  // keys, names or aliases; empty = any
  std::vector<std::string> classes;    // surface classes; empty = any
  std::optional<AxisAlignedBox> region_ship_m;
  bool include_unresolved = false;  // items without a place (they match no place filter)
};

struct HazardAnswer {
  ihm::ShipDefinition ship;
  std::vector<ItemAnswer> items;
  std::vector<Observation> unlisted;  // in the query's place: hazards seen that no item links
  std::vector<storage::IhmDocumentRecord> documents;
  std::vector<storage::RegistrationRecord> registrations;
};

// Loaded layers by key, most recent first; callers hold the cache's mutex.
template <typename T>
using Lru = std::list<std::pair<std::string, std::shared_ptr<const T>>>;
template <typename T>
std::shared_ptr<const T> LruFind(Lru<T>& lru, const std::string& key) {
  for (auto it = lru.begin(); it != lru.end(); ++it)
    if (it->first == key) {
      lru.splice(lru.begin(), lru, it);
      return lru.front().second;
    }
  return nullptr;
}
template <typename T>
void LruPut(Lru<T>& lru, const std::string& key, std::shared_ptr<const T> value, size_t capacity) {
  lru.emplace_front(key, std::move(value));
  while (lru.size() > std::max<size_t>(1, capacity)) lru.pop_back();
}

class Core {
 public:
  // Opens the catalog, recovers from an interrupted run (see RecoverAfterCrash)
  // and starts the job workers.
  static Result<std::unique_ptr<Core>> Open(const CoreOptions& options);
  ~Core();
  void Shutdown();

  Result<UploadState> StartUpload(const std::vector<storage::UploadFileRecord>& manifest);
  Result<UploadState> GetUploadStatus(const std::string& upload_id);
  Status WriteChunk(const std::string& upload_id, const std::string& path, uint64_t offset,
                    std::string_view data);
  Result<CommitResult> CommitUpload(const std::string& upload_id);

  Result<std::vector<SessionView>> ListSessions(const std::string& ship);
  Result<SessionView> GetSession(const std::string& session_id);
  Status DeleteSession(const std::string& session_id);

  JobQueue& jobs() { return *jobs_; }

  // Validates and counts; RESOURCE_EXHAUSTED past the server's limit.
  Result<PointsQuery> PreparePointsQuery(const std::string& session_id, const Region& region,
                                         uint64_t client_max_points);
  // Loads the pose's frame and builds its visible volume over the session's map.
  Result<VisibleQuery> PrepareVisibleQuery(const std::string& session_id,
                                           const pipeline::PoseSelector& pose, double max_range_m);
  // The stored hotspots, or found again with a threshold / minimum volume.
  // species: a gas.csv column or its name; empty = all.
  Result<GasQuery> GasHotspots(const std::string& session_id, const std::string& species,
                               std::optional<double> threshold,
                               std::optional<double> min_volume_m3);
  Result<std::vector<GasSamples>> SampleGas(const std::string& session_id,
                                            const std::vector<std::string>& species,
                                            const std::vector<Eigen::Vector3d>& points_m);
  // classes: names or ids, empty = all; NOT_FOUND names an unknown one.
  Result<LabelsAnswer> LabelsInRegion(const std::string& session_id, const Region& region,
                                      const std::vector<std::string>& classes, uint64_t max_voxels);
  Result<std::shared_ptr<const LabelLayerView>> ClassSummary(const std::string& session_id);
  // Resolves a class name or id of the session's layer.
  Result<uint16_t> ResolveClass(const LabelLayerView& layer, const std::string& name) const;
  Result<EvidenceAnswer> Evidence(const std::string& session_id, const EvidenceTarget& target,
                                  size_t max_images);

  // Planning (server/core_planning.cpp). A deck is its floor height and slice.
  Result<std::shared_ptr<const DeckView>> Deck(const std::string& session_id,
                                               const pipeline::DeckPlanOptions& options);
  // Deck, and its compartments and openings stored in the catalog.
  Result<std::shared_ptr<const DeckView>> Compartments(const std::string& session_id,
                                                       const pipeline::DeckPlanOptions& options);
  Result<planning::PlannedPath> PlanPath(const std::string& session_id,
                                         const pipeline::DeckPlanOptions& deck,
                                         const Eigen::Vector2d& start_m,
                                         const Eigen::Vector2d& goal_m,
                                         const planning::PathOptions& options);
  // The goal on another deck, through where the walk went between them.
  Result<planning::MultiDeckPath> PlanPathAcrossDecks(const std::string& session_id,
                                                      const pipeline::DeckPlanOptions& from,
                                                      const pipeline::DeckPlanOptions& to,
                                                      const Eigen::Vector2d& start_m,
                                                      const Eigen::Vector2d& goal_m,
                                                      const planning::PathOptions& options);
  Result<planning::TrajectoryCheck> CheckTrajectory(
      const std::string& session_id, const planning::Envelope& envelope,
      const std::vector<planning::PoseSample>& samples, const planning::CollisionOptions& options);
  Result<CutReport> CheckCut(const std::string& session_id, const CutPlan& plan);

  // IHM linking (server/core_ihm.cpp). `by` names who asked (kept with links).
  Status PutShip(const ihm::ShipDefinition& ship);
  Result<ihm::ShipDefinition> GetShip(const std::string& ship);
  Result<storage::RegistrationRecord> RegisterSession(const std::string& session_id,
                                                      const RegisterOptions& options,
                                                      const std::string& by);
  // Names compartment `id` of the session's deck at floor_z_m (PlanningService
  // Compartments) as a ship compartment standing on `deck`.
  Result<ihm::ShipCompartment> NameCompartment(const std::string& session_id, double floor_z_m,
                                               uint32_t id, const std::string& name,
                                               const std::string& deck);
  // format csv | json. all_or_nothing: any bad row and nothing is imported
  // (INVALID_ARGUMENT naming the rows); else the good rows are.
  Result<IhmImport> ImportIhm(const std::string& ship, const std::string& format,
                              const std::string& name, const std::string& content,
                              bool all_or_nothing, const std::string& by);
  // Links every placed item to the observations in its place that its
  // material's rules name; keeps existing links (and rejections). Returns how many are new.
  Result<uint64_t> LinkByRules(const std::string& ship, const std::string& by);
  // A hand link (replaces the same link's earlier state); returns its id.
  Result<int64_t> LinkItem(const std::string& ship, storage::IhmLinkRecord link);
  Status SetLinkState(int64_t link_id, const std::string& state, const std::string& by,
                      const std::string& note);
  Result<HazardAnswer> QueryHazards(const HazardQuery& query);

 private:
  explicit Core(const CoreOptions& options);
  Status RecoverAfterCrash();
  Status RunJob(const storage::JobRecord& job, const pipeline::JobProgress& progress);
  Result<std::shared_ptr<const storage::PointGrid>> OpenMap(const storage::SessionRecord& session);
  void EvictMap(const std::string& session_id);  // and its gas and label layers
  Result<std::shared_ptr<const LabelLayerView>> OpenLabels(const std::string& session_id);
  Result<std::shared_ptr<const pipeline::GasLayer>> OpenGas(const std::string& session_id);
  // The layer's species that `names` select (all when empty); NOT_FOUND names the unknown one.
  Result<std::vector<const pipeline::SpeciesLayer*>> SelectSpecies(
      const pipeline::GasLayer& layer, const std::string& session_id,
      const std::vector<std::string>& names) const;
  Result<std::shared_ptr<const planning::StructureDistance>> OpenStructure(
      const std::string& session_id);
  // Every observation of the ship's registered sessions, in the ship frame.
  Result<std::vector<Observation>> Observations(
      const ihm::ShipDefinition& ship, const std::vector<storage::RegistrationRecord>& regs);
  Result<std::vector<storage::RegistrationRecord>> Registrations(const std::string& ship);
  // Items with their places, links and evidence.
  Result<std::vector<ItemAnswer>> Items(const ihm::ShipDefinition& ship,
                                        const std::vector<Observation>& observations);
  // A session's map points, one per voxel (map alignment).
  Result<PointCloud> MapSample(const std::string& session_id, double voxel_m);
  // The session's walk: the refined trajectory, or the uploaded poses.
  Result<std::vector<StampedPose>> Walk(const std::string& session_id);
  std::shared_ptr<std::mutex> UploadLock(const std::string& upload_id);
  UploadState StateOf(storage::UploadRecord record, bool resumed) const;
  // Checks a file whose declared bytes have all arrived against its sha256 and
  // marks it complete; one that does not match is discarded, to be sent again.
  Status VerifyReceivedFile(const std::string& upload_id, const storage::UploadFileRecord& file);
  // Files whose bytes all arrived but were never verified (the server stopped
  // in between) are verified now, under the upload's lock.
  Status VerifyArrivedFiles(storage::UploadRecord& record);

  CoreOptions options_;
  storage::DataDir dir_;
  std::unique_ptr<storage::Catalog> catalog_;
  std::unique_ptr<JobQueue> jobs_;

  std::mutex start_upload_mu_;  // one StartUpload at a time: no duplicate open uploads
  std::mutex upload_locks_mu_;
  std::map<std::string, std::shared_ptr<std::mutex>> upload_locks_;

  std::mutex maps_mu_;  // LRU of open maps, most recent first
  Lru<storage::PointGrid> maps_;
  Lru<pipeline::GasLayer> gas_;                 // same LRU
  Lru<LabelLayerView> labels_;                  // same LRU
  Lru<planning::StructureDistance> structure_;  // same LRU
  Lru<DeckView> decks_;                         // by session and deck
};

// 16 random hex characters.
std::string NewId();

}  // namespace hazmap::server
