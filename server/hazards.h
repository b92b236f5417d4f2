// Hazards: the ship's frame, sessions registered to it, the IHM and the links
// between its items and what the scans observed (the rules are
// processing/ihm/linking.h's). No RPC.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "ingest/ihm_file.h"
#include "processing/ihm/ihm_location.h"
#include "processing/ihm/linking.h"
#include "processing/reconstruction/refine.h"
#include "server/map_queries.h"

namespace hazmap::server {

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

struct ItemAnswer {
  ihm::IhmItem item;
  ihm::ResolvedLocation location;  // a hand link to a compartment or region overrides the text
  std::vector<storage::IhmLinkRecord> links;
  std::vector<ihm::Observation> evidence;  // what its active instance and hotspot links point at
  bool scanned = false;                    // a registered session's map has points in the place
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
  std::vector<ihm::Observation> unlisted;  // in the query's place: hazards seen that no item links
  std::vector<storage::IhmDocumentRecord> documents;
  std::vector<storage::RegistrationRecord> registrations;
};

class Hazards {
 public:
  Hazards(const CoreOptions& options, storage::Catalog& catalog, MapCache& cache, MapQueries& maps);

  // `by` names who asked (kept with links).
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
  Status SetLinkState(int64_t link_id, storage::LinkState state, const std::string& by,
                      const std::string& note);
  Result<HazardAnswer> QueryHazards(const HazardQuery& query);

 private:
  // Every observation of the ship's registered sessions, in the ship frame.
  Result<std::vector<ihm::Observation>> Observations(
      const ihm::ShipDefinition& ship, const std::vector<storage::RegistrationRecord>& regs);
  Result<std::vector<storage::RegistrationRecord>> Registrations(const std::string& ship);
  // Items with their places, links and evidence.
  Result<std::vector<ItemAnswer>> Items(const ihm::ShipDefinition& ship,
                                        const std::vector<ihm::Observation>& observations);
  // A session's map points, one per voxel (map alignment).
  Result<PointCloud> MapSample(const std::string& session_id, double voxel_m);

  const CoreOptions& options_;
  storage::Catalog& catalog_;
  MapCache& cache_;
  MapQueries& maps_;
};

}  // namespace hazmap::server
