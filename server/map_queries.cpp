#include "server/map_queries.h"

#include <algorithm>
#include <cmath>

namespace hazmap::server {

MapQueries::MapQueries(const CoreOptions& options, storage::Catalog& catalog,
                       const storage::DataDir& dir, MapCache& cache)
    : options_(options), catalog_(catalog), dir_(dir), cache_(cache) {}

Result<std::vector<const pipeline::SpeciesLayer*>> MapQueries::SelectSpecies(
    const pipeline::GasLayer& layer, const std::string& session_id,
    const std::vector<std::string>& names) const {
  std::vector<const pipeline::SpeciesLayer*> out;
  if (names.empty())
    for (const pipeline::SpeciesLayer& s : layer.species) out.push_back(&s);
  for (const std::string& name : names) {
    const pipeline::SpeciesLayer* s = layer.Find(name);
    if (!s) {
      std::string known;
      for (const pipeline::SpeciesLayer& k : layer.species)
        known += (known.empty() ? "" : ", ") + k.name;
      return NotFound("session " + session_id + " has no gas species '" + name +
                      "'; it has: " + (known.empty() ? "none" : known));
    }
    out.push_back(s);
  }
  return out;
}

Result<GasQuery> MapQueries::GasHotspots(const std::string& session_id, const std::string& species,
                                         std::optional<double> threshold,
                                         std::optional<double> min_volume_m3) {
  if (threshold && !std::isfinite(*threshold))
    return InvalidArgument("threshold must be a finite concentration");
  if (min_volume_m3 && !(*min_volume_m3 >= 0)) return InvalidArgument("min_volume_m3 must be >= 0");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const pipeline::GasLayer> layer, cache_.Gas(session_id));
  GasQuery q;
  q.layer = layer;
  HAZMAP_ASSIGN_OR_RETURN(
      std::vector<const pipeline::SpeciesLayer*> chosen,
      SelectSpecies(*q.layer, session_id,
                    species.empty() ? std::vector<std::string>{} : std::vector{species}));
  q.species = chosen;
  if (!threshold && !min_volume_m3) {
    HAZMAP_ASSIGN_OR_RETURN(std::vector<gas::GasHotspot> rows,
                            catalog_.ListGasHotspots(session_id, ""));
    for (const pipeline::SpeciesLayer* s : q.species)
      for (const gas::GasHotspot& h : rows)
        if (h.species == s->name) q.hotspots.push_back(h);
    return q;
  }
  gas::HotspotOptions o = q.layer->options.hotspots;
  if (threshold) o.threshold = *threshold;
  if (min_volume_m3) o.min_volume_m3 = *min_volume_m3;
  for (const pipeline::SpeciesLayer* s : q.species) {
    Result<std::vector<gas::GasHotspot>> found =
        gas::FindHotspots(s->map, q.layer->inlet_world_m, s->value,
                          q.layer->walls.size() ? &q.layer->walls : nullptr, o);
    if (!found.ok()) return found.status();
    q.hotspots.insert(q.hotspots.end(), found->begin(), found->end());
  }
  return q;
}

Result<std::vector<GasSamples>> MapQueries::SampleGas(const std::string& session_id,
                                                      const std::vector<std::string>& species,
                                                      const std::vector<Eigen::Vector3d>& points) {
  if (points.size() > options_.max_gas_samples)
    return ResourceExhausted(std::to_string(points.size()) +
                             " points in one SampleGas call; the "
                             "server's limit is " +
                             std::to_string(options_.max_gas_samples));
  for (size_t i = 0; i < points.size(); ++i)
    if (!points[i].allFinite())
      return InvalidArgument("point " + std::to_string(i) + " is not finite");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const pipeline::GasLayer> layer, cache_.Gas(session_id));
  Result<std::vector<const pipeline::SpeciesLayer*>> chosen =
      SelectSpecies(*layer, session_id, species);
  if (!chosen.ok()) return chosen.status();
  std::vector<GasSamples> out;
  for (const pipeline::SpeciesLayer* s : *chosen) {
    const gas::GasMapSampler sampler(s->map);
    GasSamples g{s->name, s->unit, {}, {}, {}};
    for (const Eigen::Vector3d& p : points) {
      const gas::GasMapSampler::Sample v = sampler.At(p);
      g.mean.push_back(v.mean);
      g.variance.push_back(v.variance);
      g.confidence.push_back(v.confidence);
    }
    out.push_back(std::move(g));
  }
  return out;
}

Result<PointsQuery> MapQueries::PreparePointsQuery(const std::string& session_id,
                                                   const Region& region,
                                                   uint64_t client_max_points) {
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, cache_.Map(session));
  PointsQuery q;
  q.grid = grid;
  q.total_points = q.grid->CountInRegion(region);
  const uint64_t limit = options_.max_result_points;
  const bool client_binds = client_max_points != 0 && client_max_points <= limit;
  if (!client_binds && q.total_points > limit) {
    return ResourceExhausted("the region holds " + std::to_string(q.total_points) +
                             " points, more than the server's limit of " + std::to_string(limit) +
                             "; narrow the box or set max_points");
  }
  q.send_points = client_binds ? std::min(q.total_points, client_max_points) : q.total_points;
  q.truncated = q.send_points < q.total_points;
  return q;
}

Result<VisibleQuery> MapQueries::PrepareVisibleQuery(const std::string& session_id,
                                                     const pipeline::PoseSelector& pose,
                                                     double max_range_m) {
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, cache_.Map(session));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const pipeline::SessionPoses> poses,
                          cache_.Poses(session_id));
  Result<pipeline::PoseVolume> volume = pipeline::LoadPoseVolume(*poses, pose, max_range_m);
  if (!volume.ok()) return volume.status();
  return VisibleQuery{grid, std::move(volume).value()};
}

Result<uint16_t> MapQueries::ResolveClass(const LabelLayerView& layer,
                                          const std::string& name) const {
  for (const ingest::SurfaceClass& c : layer.classes)
    if (c.name == name || std::to_string(c.id) == name) return c.id;
  for (const pipeline::ClassTotals& t : layer.totals)
    if (std::to_string(t.label) == name) return t.label;
  std::string known;
  for (const ingest::SurfaceClass& c : layer.classes) known += (known.empty() ? "" : ", ") + c.name;
  return NotFound("class '" + name + "' is not in the session's classes (" +
                  (known.empty() ? std::string("none named") : known) + ")");
}

Result<LabelsAnswer> MapQueries::LabelsInRegion(const std::string& session_id, const Region& region,
                                                const std::vector<std::string>& classes,
                                                uint64_t max_voxels) {
  Result<std::shared_ptr<const LabelLayerView>> layer = cache_.Labels(session_id);
  if (!layer.ok()) return layer.status();
  if (max_voxels > options_.max_label_voxels)
    return ResourceExhausted("max_voxels " + std::to_string(max_voxels) +
                             " is over the server's limit of " +
                             std::to_string(options_.max_label_voxels) + "; ask for fewer");
  fusion::LabelQueryOptions o;
  o.max_voxels = max_voxels;
  for (const std::string& name : classes) {
    HAZMAP_ASSIGN_OR_RETURN(uint16_t id, ResolveClass(**layer, name));
    o.classes.push_back(id);
  }
  LabelsAnswer out;
  out.result = (*layer)->index->Query(region, o);
  out.layer = std::move(layer).value();
  return out;
}

Result<std::shared_ptr<const LabelLayerView>> MapQueries::ClassSummary(
    const std::string& session_id) {
  return cache_.Labels(session_id);
}

Result<EvidenceAnswer> MapQueries::Evidence(const std::string& session_id,
                                            const EvidenceTarget& target, size_t max_images) {
  if (int(target.instance.has_value()) + int(target.point_m.has_value()) +
          int(target.region.has_value()) !=
      1)
    return InvalidArgument("evidence needs exactly one target: an instance, a point or a region");
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const LabelLayerView> layer, cache_.Labels(session_id));
  EvidenceAnswer out;
  out.layer = layer;
  const fusion::LabelMap& map = layer->index->map();
  if (target.instance) {
    if (*target.instance == 0 || *target.instance > map.instances.size())
      return NotFound("instance " + std::to_string(*target.instance) + " does not exist: session " +
                      session_id + " has instances 1.." + std::to_string(map.instances.size()));
    out.instances.push_back(*target.instance);
    out.target_voxels = map.instances[*target.instance - 1].voxels;
    Result<std::vector<fusion::ImageEvidence>> rows =
        catalog_.ListInstanceEvidence(session_id, *target.instance);
    if (!rows.ok()) return rows.status();
    out.images = std::move(rows).value();
    if (out.images.size() > max_images) out.images.resize(max_images);
    return out;
  }
  std::optional<Region> region = target.region;
  if (target.point_m) {
    if (!target.point_m->allFinite()) return InvalidArgument("point_m must be finite");
    if (!(target.radius_m > 0 && target.radius_m <= 10))
      return InvalidArgument("radius_m must be in (0, 10] m");
    const Eigen::Vector3d r = Eigen::Vector3d::Constant(target.radius_m);
    HAZMAP_ASSIGN_OR_RETURN(Region around,
                            Region::FromAxisAligned({*target.point_m - r, *target.point_m + r}));
    region = around;
  }
  fusion::LabelQueryOptions o;
  o.max_voxels = options_.max_evidence_voxels;
  const fusion::LabelQueryResult q = layer->index->Query(*region, o);
  for (const fusion::LabelCount& c : q.instances)
    if (c.instance != 0) out.instances.push_back(c.instance);
  std::sort(out.instances.begin(), out.instances.end());
  out.instances.erase(std::unique(out.instances.begin(), out.instances.end()), out.instances.end());
  std::vector<uint32_t> selection;
  for (uint32_t v : q.voxels)
    if (!target.point_m || (map.Center(map.voxels[v]) - *target.point_m).norm() <= target.radius_m)
      selection.push_back(v);
  out.target_voxels = selection.size();
  if (selection.empty()) return out;
  if (!layer->cameras)
    return FailedPrecondition("the session's images cannot be placed: " +
                              layer->cameras_status.message());
  pipeline::EvidenceOptions eo;
  eo.max_images = max_images;
  HAZMAP_ASSIGN_OR_RETURN(std::vector<std::vector<fusion::ImageEvidence>> images,
                          pipeline::CollectEvidence(dir_.session_raw(session_id), *layer->cameras,
                                                    map, {selection}, eo, {}));
  out.images = std::move(images[0]);
  return out;
}

}  // namespace hazmap::server
