// Map queries: points in a region, the points visible from a pose, gas
// hotspots and samples, labels in a region, class summaries and evidence
// images, over the layers of the map cache. No RPC.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "server/map_cache.h"

namespace hazmap::server {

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

class MapQueries {
 public:
  MapQueries(const CoreOptions& options, storage::Catalog& catalog, const storage::DataDir& dir,
             MapCache& cache);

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

 private:
  // The layer's species that `names` select (all when empty); NOT_FOUND names the unknown one.
  Result<std::vector<const pipeline::SpeciesLayer*>> SelectSpecies(
      const pipeline::GasLayer& layer, const std::string& session_id,
      const std::vector<std::string>& names) const;

  const CoreOptions& options_;
  storage::Catalog& catalog_;
  const storage::DataDir& dir_;
  MapCache& cache_;
};

}  // namespace hazmap::server
