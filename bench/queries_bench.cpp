#include "bench/queries_bench.h"

#include <grpcpp/grpcpp.h>

#include <Eigen/Core>

#include <atomic>
#include <mutex>
#include <random>
#include <thread>

#include "clients/lib/client.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "pipeline/label_layer.h"
#include "pipeline/process_session.h"
#include "processing/fusion/label_index.h"
#include "storage/point_grid.h"

namespace hazmap::bench {
namespace {

using nlohmann::json;
namespace pb = hazmap::v1;

double Ms(Clock::time_point t0) { return 1e3 * Seconds(t0); }

json Stats(std::vector<double> ms, double seconds) {
  return {{"calls", ms.size()},
          {"qps", seconds > 0 ? double(ms.size()) / seconds : 0.0},
          {"p50_ms", Quantile(ms, 0.5)},
          {"p90_ms", Quantile(ms, 0.9)},
          {"p99_ms", Quantile(ms, 0.99)},
          {"max_ms", ms.empty() ? 0.0 : *std::max_element(ms.begin(), ms.end())}};
}

// N threads, each with its own client, calling `call` until the time is up.
template <typename Call>
Result<json> Load(const QueriesBenchOptions& o, Call&& call) {
  std::vector<std::vector<double>> ms(size_t(o.clients));
  std::atomic<bool> failed{false};
  std::mutex mu;
  Status error;
  const auto t0 = Clock::now();
  std::vector<std::thread> threads;
  for (int t = 0; t < o.clients; ++t)
    threads.emplace_back([&, t] {
      client::ClientOptions co;
      co.server = o.server;
      co.token = o.token;
      client::Client c(co);
      std::mt19937 rng(o.seed + uint32_t(t) + 1);
      while (!failed && Seconds(t0) < o.seconds_per_phase) {
        const auto c0 = Clock::now();
        if (Status s = call(c, rng); !s.ok()) {
          std::lock_guard lock(mu);
          error = s;
          failed = true;
          return;
        }
        ms[size_t(t)].push_back(Ms(c0));
      }
    });
  for (std::thread& t : threads) t.join();
  if (failed) return error;
  const double seconds = Seconds(t0);
  std::vector<double> all;
  for (const auto& v : ms) all.insert(all.end(), v.begin(), v.end());
  json out = Stats(all, seconds);
  out["clients"] = o.clients;
  out["seconds"] = seconds;
  return out;
}

}  // namespace

Result<json> RunQueriesBench(const QueriesBenchOptions& o, const Progress& say) {
  if (o.server.empty() || o.session_id.empty())
    return InvalidArgument("queries: give --server HOST:PORT and --session ID of a served map");
  if (!(o.box_m > 0) || o.clients < 1 || !(o.seconds_per_phase > 0) || o.latency_calls < 1)
    return InvalidArgument("queries: --box-m, --clients, --seconds and --calls must be > 0");
  client::ClientOptions co;
  co.server = o.server;
  co.token = o.token;
  client::Client c(co);
  HAZMAP_ASSIGN_OR_RETURN(pb::Session session, c.GetSession(o.session_id));
  say("loading the label layer of session " + o.session_id);
  pb::ClassSummaryRequest sreq;
  sreq.set_session_id(o.session_id);
  sreq.set_instances(true);
  const auto load0 = Clock::now();
  HAZMAP_ASSIGN_OR_RETURN(pb::ClassSummaryResponse summary, c.ClassSummary(sreq));
  const double first_call_s = Seconds(load0);
  if (summary.instances_size() == 0)
    return FailedPrecondition("queries: the session's label layer has no instances");
  // Box centres on labelled surfaces: a random instance's voxel region.
  std::vector<Eigen::Vector3d> lo, hi;
  for (const pb::LabelInstance& i : summary.instances()) {
    lo.emplace_back(i.bounds().min_m().x(), i.bounds().min_m().y(), i.bounds().min_m().z());
    hi.emplace_back(i.bounds().max_m().x(), i.bounds().max_m().y(), i.bounds().max_m().z());
  }
  auto box_request = [&](std::mt19937& rng) {
    std::uniform_int_distribution<size_t> pick(0, lo.size() - 1);
    std::uniform_real_distribution<double> u(0, 1);
    const size_t k = pick(rng);
    Eigen::Vector3d centre;
    for (int a = 0; a < 3; ++a) centre[a] = lo[k][a] + u(rng) * (hi[k][a] - lo[k][a]);
    pb::LabelsInRegionRequest req;
    req.set_session_id(o.session_id);
    pb::AxisAlignedBox* b = req.mutable_region()->mutable_aabb();
    b->mutable_min_m()->set_x(centre.x() - 0.5 * o.box_m);
    b->mutable_min_m()->set_y(centre.y() - 0.5 * o.box_m);
    b->mutable_min_m()->set_z(centre.z() - 0.5 * o.box_m);
    b->mutable_max_m()->set_x(centre.x() + 0.5 * o.box_m);
    b->mutable_max_m()->set_y(centre.y() + 0.5 * o.box_m);
    b->mutable_max_m()->set_z(centre.z() + 0.5 * o.box_m);
    return req;
  };
  uint64_t total_voxels = 0;
  for (const pb::ClassTotals& t : summary.classes()) total_voxels += t.voxels();

  say("latency: " + std::to_string(o.latency_calls) + " sequential LabelsInRegion calls");
  std::vector<double> ms;
  std::vector<double> voxels, classes;
  std::mt19937 rng(o.seed);
  for (int i = 0; i < o.latency_calls; ++i) {
    const pb::LabelsInRegionRequest req = box_request(rng);
    const auto t0 = Clock::now();
    HAZMAP_ASSIGN_OR_RETURN(pb::LabelsInRegionResponse r, c.LabelsInRegion(req));
    ms.push_back(Ms(t0));
    uint64_t n = 0;
    for (const pb::ClassCount& k : r.classes()) n += k.voxels();
    voxels.push_back(double(n));
    classes.push_back(double(r.classes_size()));
  }
  json latency = Stats(ms, 0);
  latency.erase("qps");
  latency["median_voxels_counted"] = Median(voxels);
  latency["median_classes"] = Median(classes);

  json in_process;
  if (!o.map_dir.empty()) {
    // The same boxes in process: the index against counting the points' labels.
    say("in process: label index vs a plain scan of the points, " + std::to_string(o.scan_calls) +
        " boxes");
    Result<fusion::LabelMap> map = pipeline::ReadLabelGridsOf(o.map_dir);
    if (!map.ok()) return map.status();
    const fusion::LabelIndex index(
        std::make_shared<const fusion::LabelMap>(std::move(map).value()));
    Result<std::shared_ptr<const storage::PointGrid>> grid =
        storage::PointGrid::Open(std::filesystem::path(o.map_dir) / pipeline::kPointsGrid);
    if (!grid.ok()) return grid.status();
    std::vector<double> index_ms, scan_ms, scan_points;
    std::mt19937 scan_rng(o.seed + 1000);
    for (int i = 0; i < o.scan_calls; ++i) {
      const pb::AxisAlignedBox b = box_request(scan_rng).region().aabb();
      const Region region =
          *Region::FromAxisAligned({{b.min_m().x(), b.min_m().y(), b.min_m().z()},
                                    {b.max_m().x(), b.max_m().y(), b.max_m().z()}});
      auto t0 = Clock::now();
      const fusion::LabelQueryResult q = index.Query(region, {});
      index_ms.push_back(Ms(t0));
      t0 = Clock::now();
      std::vector<uint64_t> per_class(65536, 0);
      uint64_t points = 0;
      (*grid)->VisitRegion(region, 1 << 16, UINT64_MAX, [&](const PointCloud& c) {
        for (uint16_t l : c.label) ++per_class[l];
        points += c.size();
        return true;
      });
      scan_ms.push_back(Ms(t0));
      scan_points.push_back(double(points));
      if (q.classes.empty() && points > 0 && per_class[0] < points)
        return Internal("the index found no class where the points have one");
    }
    in_process = {
        {"boxes", o.scan_calls},
        {"index_p50_ms", Quantile(index_ms, 0.5)},
        {"index_p99_ms", Quantile(index_ms, 0.99)},
        {"scan_p50_ms", Quantile(scan_ms, 0.5)},
        {"scan_p99_ms", Quantile(scan_ms, 0.99)},
        {"scan_median_points", Median(scan_points)},
        {"scan_to_index_p50", Quantile(scan_ms, 0.5) / std::max(1e-9, Quantile(index_ms, 0.5))}};
  }

  auto noop = [](client::Client& cl, std::mt19937&) -> Status {
    thread_local std::unique_ptr<grpc::health::v1::Health::Stub> stub;
    if (!stub) stub = grpc::health::v1::Health::NewStub(cl.channel());
    grpc::ClientContext ctx;
    grpc::health::v1::HealthCheckRequest req;
    grpc::health::v1::HealthCheckResponse resp;
    const grpc::Status s = stub->Check(&ctx, req, &resp);
    return s.ok() ? Status::Ok()
                  : Status{StatusCode::kUnavailable, "health check: " + s.error_message()};
  };
  say("throughput: no-op RPC (health check), " + std::to_string(o.clients) + " clients");
  HAZMAP_ASSIGN_OR_RETURN(json noop_load, Load(o, noop));
  say("throughput: LabelsInRegion, " + std::to_string(o.clients) + " clients");
  Result<json> labels_load = Load(o, [&](client::Client& cl, std::mt19937& r) -> Status {
    Result<pb::LabelsInRegionResponse> resp = cl.LabelsInRegion(box_request(r));
    return resp.ok() ? Status::Ok() : resp.status();
  });
  if (!labels_load.ok()) return labels_load.status();
  const double ratio =
      (*labels_load)["qps"].get<double>() / std::max(1e-9, noop_load["qps"].get<double>());
  return json{{"server", o.server},
              {"session", o.session_id},
              {"map_points", session.map().point_count()},
              {"label_voxels", total_voxels},
              {"instances", summary.instances_size()},
              {"box_m", o.box_m},
              {"first_call_s", first_call_s},
              {"latency", latency},
              {"noop", noop_load},
              {"labels", *labels_load},
              {"labels_to_noop_qps", ratio},
              {"in_process", in_process}};
}

}  // namespace hazmap::bench
