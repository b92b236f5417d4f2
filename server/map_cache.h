// The layers queries read from a session's map, opened once and kept (least
// recently used first out): the points grid, the gas and label layers, the
// structure's distance field and deck plans. No RPC.
#pragma once

#include <algorithm>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "pipeline/deck_planning.h"
#include "pipeline/gas_mapping.h"
#include "pipeline/label_layer.h"
#include "pipeline/visible_points.h"
#include "processing/fusion/label_index.h"
#include "processing/planning/collision.h"
#include "processing/planning/path_planner.h"
#include "server/core_options.h"
#include "storage/catalog.h"
#include "storage/files.h"
#include "storage/point_grid.h"

namespace hazmap::server {

// A session's label layer as queries use it, cached beside its map.
struct LabelLayerView {
  std::shared_ptr<const fusion::LabelIndex> index;
  std::vector<ingest::SurfaceClass> classes;
  std::vector<pipeline::ClassTotals> totals;
  std::optional<pipeline::SessionCameras> cameras;  // when the raw session has them
  Status cameras_status;                            // why not, otherwise
  std::string ClassName(uint16_t label) const { return pipeline::ClassName(classes, label); }
};

// A deck's plan as planning queries use it, cached beside the session's map.
struct DeckView {
  pipeline::DeckPlan plan;
  planning::ClearanceMap clearance;  // over plan.grid (a DeckView is never copied)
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

class MapCache {
 public:
  MapCache(const CoreOptions& options, storage::Catalog& catalog, const storage::DataDir& dir);

  // FAILED_PRECONDITION while the session has no map yet.
  Result<std::shared_ptr<const storage::PointGrid>> Map(const storage::SessionRecord& session);
  Result<std::shared_ptr<const pipeline::GasLayer>> Gas(const std::string& session_id);
  Result<std::shared_ptr<const LabelLayerView>> Labels(const std::string& session_id);
  // The distance to the map's structure (collision checks).
  Result<std::shared_ptr<const planning::StructureDistance>> Structure(
      const std::string& session_id);
  // A deck's plan, by its floor height and slice.
  Result<std::shared_ptr<const DeckView>> Deck(const std::string& session_id,
                                               const pipeline::DeckPlanOptions& options);
  // The session's frames, its trajectory (the refined one once its map is
  // written) and the lidar's field of view: what placing a pose needs.
  Result<std::shared_ptr<const pipeline::SessionPoses>> Poses(const std::string& session_id);
  // The session's walk: the refined trajectory, or the uploaded poses.
  Result<std::vector<StampedPose>> Walk(const std::string& session_id);
  // Forgets everything of the session (its map was rewritten or deleted).
  void Evict(const std::string& session_id);

 private:
  // The session's map record; FAILED_PRECONDITION, saying what to wait for, before its job wrote
  // one.
  Result<storage::MapRecord> MapRecordOf(const storage::SessionRecord& session);

  const CoreOptions& options_;
  storage::Catalog& catalog_;
  const storage::DataDir& dir_;
  std::mutex mu_;  // guards the LRUs, most recent first
  Lru<storage::PointGrid> maps_;
  Lru<pipeline::GasLayer> gas_;
  Lru<LabelLayerView> labels_;
  Lru<planning::StructureDistance> structure_;
  Lru<DeckView> decks_;  // by session and deck
  Lru<pipeline::SessionPoses> poses_;
};

}  // namespace hazmap::server
