// hazmapd's core: the data directory and catalog, recovery after a crash,
// the processing jobs and sessions, and the parts that answer calls (uploads,
// map queries, planning, hazards). Knows nothing of gRPC; the services
// translate.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "server/core_options.h"
#include "server/hazards.h"
#include "server/job_queue.h"
#include "server/map_cache.h"
#include "server/map_queries.h"
#include "server/planning_queries.h"
#include "server/uploads.h"
#include "storage/catalog.h"
#include "storage/files.h"

namespace hazmap::server {

struct SessionView {
  storage::SessionRecord session;
  std::optional<storage::JobRecord> job;
  std::optional<storage::MapRecord> map;
  std::vector<std::string> map_stages;  // from the map directory's map.json
};

class Core {
 public:
  // Opens the catalog, recovers from an interrupted run (see RecoverAfterCrash)
  // and starts the job workers.
  static Result<std::unique_ptr<Core>> Open(const CoreOptions& options);
  ~Core();
  void Shutdown();

  Result<std::vector<SessionView>> ListSessions(const std::string& ship);
  Result<SessionView> GetSession(const std::string& session_id);
  Status DeleteSession(const std::string& session_id);

  JobQueue& jobs() { return *jobs_; }
  Uploads& uploads() { return *uploads_; }
  MapQueries& maps() { return *maps_; }
  PlanningQueries& planning() { return *planning_; }
  Hazards& hazards() { return *hazards_; }

 private:
  explicit Core(const CoreOptions& options);
  Status RecoverAfterCrash();
  Status RunJob(const storage::JobRecord& job, const pipeline::JobProgress& progress);

  CoreOptions options_;
  storage::DataDir dir_;
  std::unique_ptr<storage::Catalog> catalog_;
  std::unique_ptr<MapCache> cache_;
  std::unique_ptr<JobQueue> jobs_;
  std::unique_ptr<Uploads> uploads_;
  std::unique_ptr<MapQueries> maps_;
  std::unique_ptr<PlanningQueries> planning_;
  std::unique_ptr<Hazards> hazards_;
};

}  // namespace hazmap::server
