#include "server/map_cache.h"

#include <cstdio>

namespace hazmap::server {
namespace {

std::string DeckKey(const std::string& session_id, const pipeline::DeckPlanOptions& o) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "/%.4f/%.4f/%.4f/%.4f/%.4f/%.4f", o.slice.floor_z_m,
                o.slice.slice_min_above_floor_m, o.slice.slice_max_above_floor_m, o.slice.cell_m,
                o.skeleton.clearance_m, o.compartments.max_opening_width_m);
  return session_id + buf;
}

}  // namespace

MapCache::MapCache(const CoreOptions& options, storage::Catalog& catalog,
                   const storage::DataDir& dir)
    : options_(options), catalog_(catalog), dir_(dir) {}

Result<storage::MapRecord> MapCache::MapRecordOf(const storage::SessionRecord& session) {
  HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::MapRecord> record, catalog_.GetMap(session.id));
  if (!record)
    return FailedPrecondition("session " + session.id + " has no map yet (state " +
                              storage::StateName(session.state) +
                              "); wait for its job with 'hazmap jobs watch'");
  return std::move(*record);
}

Result<std::shared_ptr<const storage::PointGrid>> MapCache::Map(
    const storage::SessionRecord& session) {
  const std::string& session_id = session.id;
  {
    std::lock_guard lock(mu_);
    if (auto hit = LruFind(maps_, session_id)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(storage::MapRecord record, MapRecordOf(session));
  Result<std::shared_ptr<const storage::PointGrid>> grid =
      storage::PointGrid::Open(dir_.session(session_id) / record.file);
  if (!grid.ok()) return grid.status();
  std::lock_guard lock(mu_);
  LruPut(maps_, session_id, *grid, options_.map_cache_size);
  return *grid;
}

void MapCache::Evict(const std::string& session_id) {
  std::lock_guard lock(mu_);
  maps_.remove_if([&](const auto& e) { return e.first == session_id; });
  gas_.remove_if([&](const auto& e) { return e.first == session_id; });
  structure_.remove_if([&](const auto& e) { return e.first == session_id; });
  decks_.remove_if([&](const auto& e) { return e.first.rfind(session_id + "/", 0) == 0; });
  labels_.remove_if([&](const auto& e) { return e.first == session_id; });
  poses_.remove_if([&](const auto& e) { return e.first == session_id; });
}

Result<std::shared_ptr<const pipeline::GasLayer>> MapCache::Gas(const std::string& session_id) {
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  {
    std::lock_guard lock(mu_);
    if (auto hit = LruFind(gas_, session_id)) return hit;
  }
  HAZMAP_RETURN_IF_ERROR(MapRecordOf(session).status());
  Result<std::optional<pipeline::GasLayer>> layer =
      pipeline::ReadGasLayer(dir_.session_map(session_id));
  if (!layer.ok()) return layer.status();
  if (!*layer)
    return FailedPrecondition("session " + session_id +
                              " has no gas layer: its upload had no gas.csv, or it was "
                              "processed with gas mapping off");
  auto shared = std::make_shared<const pipeline::GasLayer>(std::move(**layer));
  std::lock_guard lock(mu_);
  LruPut(gas_, session_id, shared, options_.map_cache_size);
  return shared;
}

Result<std::shared_ptr<const LabelLayerView>> MapCache::Labels(const std::string& session_id) {
  {
    std::lock_guard lock(mu_);
    if (auto hit = LruFind(labels_, session_id)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  HAZMAP_RETURN_IF_ERROR(MapRecordOf(session).status());
  const std::filesystem::path map_dir = dir_.session_map(session_id);
  HAZMAP_ASSIGN_OR_RETURN(std::optional<pipeline::LabelManifest> manifest,
                          pipeline::ReadLabelManifest(map_dir));
  if (!manifest)
    return FailedPrecondition("session " + session_id +
                              " has no label layer: its upload had no camera images, or it was "
                              "processed with fusion off");
  Result<fusion::LabelMap> map = pipeline::ReadLabelGridsOf(map_dir);
  if (!map.ok()) return map.status();
  auto view = std::make_shared<LabelLayerView>();
  view->classes = manifest->classes;
  view->totals = pipeline::SummariseClasses(*map);
  view->index = std::make_shared<const fusion::LabelIndex>(
      std::make_shared<const fusion::LabelMap>(std::move(map).value()));
  Result<std::shared_ptr<const pipeline::SessionPoses>> poses = Poses(session_id);
  Result<pipeline::SessionCameras> cameras = poses.ok()
                                                 ? pipeline::LoadSessionCameras(**poses)
                                                 : Result<pipeline::SessionCameras>(poses.status());
  if (cameras.ok())
    view->cameras = std::move(cameras).value();
  else
    view->cameras_status = cameras.status();
  std::shared_ptr<const LabelLayerView> shared = std::move(view);
  std::lock_guard lock(mu_);
  LruPut(labels_, session_id, shared, options_.map_cache_size);
  return shared;
}

Result<std::shared_ptr<const planning::StructureDistance>> MapCache::Structure(
    const std::string& session_id) {
  {
    std::lock_guard lock(mu_);
    if (auto hit = LruFind(structure_, session_id)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, Map(session));
  PointCloud xyz;
  const Region all =
      *Region::FromAxisAligned({Eigen::Vector3d::Constant(-1e7), Eigen::Vector3d::Constant(1e7)});
  grid->VisitRegion(all, 1 << 16, UINT64_MAX, [&](const PointCloud& chunk) {
    xyz.xyz_m.insert(xyz.xyz_m.end(), chunk.xyz_m.begin(), chunk.xyz_m.end());
    return true;
  });
  auto field = std::make_shared<const planning::StructureDistance>(
      xyz, planning::StructureDistanceOptions{});
  std::lock_guard lock(mu_);
  LruPut(structure_, session_id, field, options_.map_cache_size);
  return field;
}

Result<std::shared_ptr<const DeckView>> MapCache::Deck(const std::string& session_id,
                                                       const pipeline::DeckPlanOptions& options) {
  const std::string key = DeckKey(session_id, options);
  {
    std::lock_guard lock(mu_);
    if (auto hit = LruFind(decks_, key)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, Map(session));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> walk, Walk(session_id));
  Result<pipeline::DeckPlan> plan = pipeline::PlanDeck(*grid, walk, options, {});
  if (!plan.ok()) return plan.status();
  auto view = std::make_shared<DeckView>();
  view->plan = std::move(plan).value();
  view->clearance = planning::ComputeClearance(view->plan.grid);
  std::lock_guard lock(mu_);
  LruPut(decks_, key, std::shared_ptr<const DeckView>(view), options_.deck_cache_size);
  return std::shared_ptr<const DeckView>(view);
}

Result<std::shared_ptr<const pipeline::SessionPoses>> MapCache::Poses(
    const std::string& session_id) {
  {
    std::lock_guard lock(mu_);
    if (auto hit = LruFind(poses_, session_id)) return hit;
  }
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::FrameRecord> frames,
                          catalog_.ListFrames(session_id));
  HAZMAP_ASSIGN_OR_RETURN(pipeline::SessionPoses poses,
                          pipeline::LoadSessionPoses(dir_.session_raw(session_id), frames,
                                                     dir_.session_map(session_id)));
  auto shared = std::make_shared<const pipeline::SessionPoses>(std::move(poses));
  std::lock_guard lock(mu_);
  LruPut(poses_, session_id, shared, options_.map_cache_size);
  return shared;
}

Result<std::vector<StampedPose>> MapCache::Walk(const std::string& session_id) {
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const pipeline::SessionPoses> poses, Poses(session_id));
  return poses->trajectory->poses();
}

}  // namespace hazmap::server
