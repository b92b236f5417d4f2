// hazmap-bench visibility: the visible volume (processing/visibility/visibility.h) side by
// side with Open3D's hidden point removal (Katz et al.) on the same clouds and
// poses, for accuracy against the simulator's exact ray-cast visibility and
// for speed on a cloud of >= 20 M points.
#include "bench/visibility_bench.h"

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <open3d/geometry/PointCloud.h>
#include <open3d/geometry/TriangleMesh.h>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>

#include "clients/lib/client.h"
#include "ingest/pcd.h"
#include "ingest/session.h"
#include "pipeline/process_session.h"
#include "pipeline/visible_points.h"
#include "sim/truth.h"
#include "storage/point_grid.h"

namespace hazmap::bench {
namespace {

using nlohmann::json;

Result<std::vector<storage::FrameRecord>> FramesOf(const std::filesystem::path& session_dir) {
  ingest::ValidateOptions vo;
  vo.verify_checksums = false;  // validated when it was written; 8 GB of hashing otherwise
  HAZMAP_ASSIGN_OR_RETURN(ingest::SessionInfo info, ingest::ValidateSessionDir(session_dir, vo));
  std::vector<storage::FrameRecord> frames;
  for (size_t i = 0; i < info.frame_paths.size(); ++i)
    frames.push_back({static_cast<uint32_t>(i), info.frame_paths[i], info.trajectory[i]});
  return frames;
}

std::vector<Eigen::Vector3f> PointsIn(const storage::PointGrid& grid, const AxisAlignedBox& box) {
  std::vector<Eigen::Vector3f> out;
  out.reserve(grid.CountInRegion(*Region::FromAxisAligned(box)));
  grid.VisitRegion(*Region::FromAxisAligned(box), 1 << 16, UINT64_MAX, [&](const PointCloud& c) {
    out.insert(out.end(), c.xyz_m.begin(), c.xyz_m.end());
    return true;
  });
  return out;
}

AxisAlignedBox CubeAround(const Eigen::Vector3d& c, double side_m) {
  return {c - Eigen::Vector3d::Constant(0.5 * side_m), c + Eigen::Vector3d::Constant(0.5 * side_m)};
}

struct HprRun {
  std::vector<size_t> kept;
  double seconds = 0;
};

// Open3D's hidden point removal from the sensor position, as the ship-mapping paper and the
// Open3D documentation call it.
HprRun Hpr(const std::vector<Eigen::Vector3f>& cloud, const Eigen::Vector3d& eye, double radius) {
  open3d::geometry::PointCloud pcd;
  pcd.points_.reserve(cloud.size());
  for (const auto& p : cloud) pcd.points_.push_back(p.cast<double>());
  HprRun run;
  const auto t0 = Clock::now();
  auto [mesh, kept] = pcd.HiddenPointRemoval(eye, radius);
  run.seconds = Seconds(t0);
  run.kept = std::move(kept);
  return run;
}

// Open3D's recommended radius: 100 x the cloud's bounding-box diagonal.
double RecommendedRadius(const std::vector<Eigen::Vector3f>& cloud) {
  Eigen::AlignedBox3f box;
  for (const auto& p : cloud) box.extend(p);
  return 100.0 * box.diagonal().norm();
}

// HPR assumes a spherical field of view; its answer is cut to the lidar's
// field of view and range before scoring, which can only help it.
std::vector<uint8_t> InFov(const std::vector<Eigen::Vector3f>& cloud,
                           const std::vector<size_t>& kept, const Eigen::Isometry3d& T_world_lidar,
                           const visibility::LidarFov& fov) {
  std::vector<uint8_t> out(cloud.size(), 0);
  const Eigen::Isometry3d T = T_world_lidar.inverse();
  for (size_t i : kept) {
    const Eigen::Vector3d p = T * cloud[i].cast<double>();
    const double r = p.norm();
    out[i] = r >= fov.min_range_m && r <= fov.max_range_m && fov.Contains(p / r);
  }
  return out;
}

struct Score {
  double precision = 0, recall = 0;
  uint64_t kept = 0;
};

Score ScoreAgainst(const std::vector<uint8_t>& ours, const std::vector<uint8_t>& truth) {
  uint64_t tp = 0, fp = 0, fn = 0;
  for (size_t i = 0; i < truth.size(); ++i) {
    tp += ours[i] && truth[i];
    fp += ours[i] && !truth[i];
    fn += !ours[i] && truth[i];
  }
  Score s;
  s.kept = tp + fp;
  s.precision = tp + fp ? double(tp) / double(tp + fp) : 1.0;
  s.recall = tp + fn ? double(tp) / double(tp + fn) : 1.0;
  return s;
}

// Classifies on all threads of the arena.
size_t ClassifyParallel(const visibility::VisibleVolume& v,
                        const std::vector<Eigen::Vector3f>& cloud, const Eigen::Isometry3d& T,
                        std::vector<uint8_t>& visible) {
  visible.resize(cloud.size());
  return tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, cloud.size(), 1 << 16), size_t{0},
      [&](const tbb::blocked_range<size_t>& r, size_t n) {
        return n + v.Classify(cloud.data() + r.begin(), r.size(), T, visible.data() + r.begin());
      },
      std::plus<>());
}

// `on_truth`: the cloud is the truth's observed surface and the poses are the
// true ones, which measures the method alone; otherwise the processed map and
// its refined poses, which adds the map's own errors (drift between passes
// moves points by more than the exact test's 5 cm tolerance).
Result<json> Accuracy(const VisibilityBenchOptions& o, bool on_truth, const Progress& say) {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::FrameRecord> frames, FramesOf(o.session_dir));
  HAZMAP_ASSIGN_OR_RETURN(sim::Truth truth, sim::LoadTruth(o.session_dir));
  Result<std::shared_ptr<const storage::PointGrid>> grid =
      storage::PointGrid::Open(o.map_dir / pipeline::kPointsGrid);
  if (!grid.ok()) return grid.status();
  HAZMAP_ASSIGN_OR_RETURN(visibility::LidarFov fov, ingest::ReadLidarFov(o.session_dir));
  if (truth.trajectory.size() != frames.size())
    return FailedPrecondition("truth/trajectory.txt and trajectory.txt differ in length");

  std::filesystem::path volume_map_dir = o.map_dir;
  if (on_truth) {
    for (size_t i = 0; i < frames.size(); ++i) frames[i].pose = truth.trajectory[i];
    volume_map_dir.clear();  // deskew with the true trajectory, not the refined one
  }
  json poses = json::array();
  std::vector<double> ours_p, ours_r, ours_s, seed_p, seed_r, rec_p, rec_r;
  const size_t n = frames.size();
  for (int i = 0; i < o.poses; ++i) {
    const uint32_t k = static_cast<uint32_t>(n * (0.05 + 0.9 * (i + 0.5) / o.poses));
    Result<pipeline::PoseVolume> pv =
        pipeline::LoadPoseVolume(o.session_dir, frames, volume_map_dir,
                                 pipeline::PoseSelector{k, std::nullopt}, 0.0, o.volume);
    if (!pv.ok()) return pv.status();
    const Eigen::Isometry3d& T_map = pv->T_world_lidar;
    const AxisAlignedBox cube = CubeAround(T_map.translation(), o.box_m);
    std::vector<Eigen::Vector3f> cloud;
    if (on_truth) {
      for (const Eigen::Vector3f& p : truth.observed_surface_m)
        if ((p.cast<double>().array() >= cube.min_m.array()).all() &&
            (p.cast<double>().array() <= cube.max_m.array()).all())
          cloud.push_back(p);
    } else {
      cloud = PointsIn(**grid, cube);
    }
    // Exact visibility: the map's points brought into the true world frame by
    // the local drift at this pose, ray-cast against the true scene.
    const Eigen::Isometry3d& T_true = truth.trajectory[k].T_world_lidar;
    const Eigen::Isometry3d to_true = T_true * T_map.inverse();
    std::vector<uint8_t> exact(cloud.size());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, cloud.size(), 4096),
                      [&](const tbb::blocked_range<size_t>& r) {
                        for (size_t j = r.begin(); j < r.end(); ++j)
                          exact[j] = sim::IsVisible(truth.scene, truth.lidar, T_true,
                                                    to_true * cloud[j].cast<double>());
                      });
    std::vector<uint8_t> ours;
    const auto t0 = Clock::now();
    ClassifyParallel(pv->volume, cloud, T_map, ours);
    const double ours_s_pose = Seconds(t0);
    const Score so = ScoreAgainst(ours, exact);
    json pose = {{"frame", k},
                 {"points_in", cloud.size()},
                 {"exact_visible", std::count(exact.begin(), exact.end(), 1)},
                 {"ours",
                  {{"kept", so.kept},
                   {"precision", so.precision},
                   {"recall", so.recall},
                   {"seconds", ours_s_pose}}}};
    ours_p.push_back(so.precision), ours_r.push_back(so.recall), ours_s.push_back(ours_s_pose);
    if (i < o.hpr_poses) {
      const double radii[2] = {1e4, RecommendedRadius(cloud)};
      const char* names[2] = {"hpr_seed_radius", "hpr_recommended_radius"};
      for (int m = 0; m < 2; ++m) {
        const HprRun run = Hpr(cloud, T_map.translation(), radii[m]);
        const Score sh = ScoreAgainst(InFov(cloud, run.kept, T_map, fov), exact);
        pose[names[m]] = {{"radius", radii[m]},     {"kept_all", run.kept.size()},
                          {"kept_in_fov", sh.kept}, {"precision", sh.precision},
                          {"recall", sh.recall},    {"seconds", run.seconds}};
        (m == 0 ? seed_p : rec_p).push_back(sh.precision);
        (m == 0 ? seed_r : rec_r).push_back(sh.recall);
      }
    }
    say(std::string(on_truth ? "accuracy (truth surface)" : "accuracy (map)") + ": pose " +
        std::to_string(i + 1) + "/" + std::to_string(o.poses) + " frame " + std::to_string(k) +
        ": " + std::to_string(cloud.size()) + " points, ours P " + std::to_string(so.precision) +
        " R " + std::to_string(so.recall));
    poses.push_back(pose);
  }
  json out = {
      {"session", o.session_dir.string()},
      {"cloud", on_truth ? "truth/observed_surface.pcd, true poses"
                         : (o.map_dir / pipeline::kPointsGrid).string() + ", refined poses"},
      {"box_m", o.box_m},
      {"poses", poses},
      {"median",
       {{"ours",
         {{"precision", Median(ours_p)},
          {"recall", Median(ours_r)},
          {"seconds", Median(ours_s)}}}}}};
  if (!seed_p.empty()) {
    out["median"]["hpr_seed_radius"] = {{"precision", Median(seed_p)}, {"recall", Median(seed_r)}};
    out["median"]["hpr_recommended_radius"] = {{"precision", Median(rec_p)},
                                               {"recall", Median(rec_r)}};
  }
  return out;
}

Result<json> Speed(const VisibilityBenchOptions& o, const Progress& say) {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::FrameRecord> frames, FramesOf(o.speed_session_dir));
  Result<std::shared_ptr<const storage::PointGrid>> grid =
      storage::PointGrid::Open(o.speed_map_dir / pipeline::kPointsGrid);
  if (!grid.ok()) return grid.status();
  const uint32_t k = o.speed_frame >= 0 ? static_cast<uint32_t>(o.speed_frame)
                                        : static_cast<uint32_t>(frames.size() / 2);
  auto t0 = Clock::now();
  Result<pipeline::PoseVolume> pv =
      pipeline::LoadPoseVolume(o.speed_session_dir, frames, o.speed_map_dir,
                               pipeline::PoseSelector{k, std::nullopt}, 0.0, o.volume);
  if (!pv.ok()) return pv.status();
  const double load_s = Seconds(t0);
  // Grow a cube around the pose until it holds enough points.
  double side = 20.0;
  const Eigen::Vector3d c = pv->T_world_lidar.translation();
  while ((*grid)->CountInRegion(*Region::FromAxisAligned(CubeAround(c, side))) < o.speed_points &&
         side < 400.0)
    side *= 1.25;
  const std::vector<Eigen::Vector3f> cloud = PointsIn(**grid, CubeAround(c, side));
  say("speed: " + std::to_string(cloud.size()) + " points in a " + std::to_string(side) +
      " m cube around frame " + std::to_string(k));

  // The volume alone (hull + direction lookup), from the deskewed frame.
  HAZMAP_ASSIGN_OR_RETURN(PointCloud frame,
                          ingest::ReadPcd(o.speed_session_dir / frames[k].path, "frame"));
  double build_s = 1e9;
  for (int rep = 0; rep < 3; ++rep) {
    t0 = Clock::now();
    visibility::VisibleVolumeOptions vo = o.volume;
    vo.fov = pv->volume_fov;
    Result<visibility::VisibleVolume> v = visibility::VisibleVolume::Build(frame.xyz_m, vo);
    if (!v.ok()) return v.status();
    build_s = std::min(build_s, Seconds(t0));
  }
  std::vector<uint8_t> visible(cloud.size());
  double one_core_s = 1e9;
  size_t kept = 0;
  for (int rep = 0; rep < 3; ++rep) {
    t0 = Clock::now();
    kept = pv->volume.Classify(cloud.data(), cloud.size(), pv->T_world_lidar, visible.data());
    one_core_s = std::min(one_core_s, Seconds(t0));
  }
  double all_s = 1e9;
  for (int rep = 0; rep < 3; ++rep) {
    t0 = Clock::now();
    ClassifyParallel(pv->volume, cloud, pv->T_world_lidar, visible);
    all_s = std::min(all_s, Seconds(t0));
  }
  // The query's path: candidates pruned by the volume's box in the grid.
  t0 = Clock::now();
  Result<pipeline::VisibleCounts> query = pipeline::VisitVisiblePoints(
      **grid, *pv, 1 << 16, {}, [](const PointCloud&) { return true; });
  if (!query.ok()) return query.status();
  const double query_s = Seconds(t0);
  const double ours_total_s = build_s + one_core_s;
  json out = {{"session", o.speed_session_dir.string()},
              {"map", o.speed_map_dir.string()},
              {"frame", k},
              {"cube_m", side},
              {"points_in", cloud.size()},
              {"ours",
               {{"kept", kept},
                {"frame_load_deskew_build_s", load_s},
                {"build_s", build_s},
                {"test_one_core_s", one_core_s},
                {"test_one_core_points_per_s", cloud.size() / one_core_s},
                {"build_and_test_one_core_points_per_s", cloud.size() / ours_total_s},
                {"test_all_threads_s", all_s},
                {"test_all_threads_points_per_s", cloud.size() / all_s},
                {"query_from_grid_s", query_s},
                {"query_tested_points", query->tested},
                {"query_visible_points", query->visible}}}};
  if (o.speed_hpr) {
    const double radii[2] = {1e4, RecommendedRadius(cloud)};
    const char* names[2] = {"hpr_seed_radius", "hpr_recommended_radius"};
    for (int m = 0; m < 2; ++m) {
      say(std::string("speed: Open3D HiddenPointRemoval, ") + names[m] + " ...");
      const HprRun run = Hpr(cloud, c, radii[m]);
      out[names[m]] = {{"radius", radii[m]},
                       {"kept", run.kept.size()},
                       {"seconds", run.seconds},
                       {"points_per_s", cloud.size() / run.seconds},
                       {"ours_one_core_build_and_test_ratio",
                        (cloud.size() / ours_total_s) / (cloud.size() / run.seconds)}};
    }
  }
  return out;
}

// Reads /proc/<pid>/status's VmRSS / VmHWM of the server, in MiB (0 if not local).
double ServerMemoryMiB(int pid, const char* field) {
  if (pid <= 0) return 0;
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind(field, 0) == 0) return std::stod(line.substr(std::strlen(field) + 1)) / 1024.0;
  return 0;
}

Result<json> Latency(const VisibilityBenchOptions& o, const Progress& say) {
  client::ClientOptions co;
  co.server = o.latency_server;
  co.token = o.latency_token;
  client::Client c(co);
  HAZMAP_ASSIGN_OR_RETURN(hazmap::v1::Session session, c.GetSession(o.latency_session_id));
  const uint32_t frames = session.frame_count();
  std::vector<double> ms, first_ms;
  std::vector<uint64_t> counts;
  double rss_before = ServerMemoryMiB(o.latency_server_pid, "VmRSS:"), rss_peak = 0;
  for (int i = 0; i < o.latency_calls; ++i) {
    hazmap::v1::VisiblePointsRequest req;
    req.set_session_id(o.latency_session_id);
    req.set_frame_index(static_cast<uint32_t>(frames * (0.05 + 0.9 * (i + 0.5) / o.latency_calls)));
    uint64_t points = 0;
    double first = -1;
    const auto t0 = Clock::now();
    Status s = c.VisiblePoints(req, 60, [&](const hazmap::v1::VisiblePointsChunk& m) {
      points += m.points().xyz_m_size() / 3;
      if (first < 0 && m.points().xyz_m_size() > 0) first = 1e3 * Seconds(t0);
    });
    if (!s.ok()) return s;
    ms.push_back(1e3 * Seconds(t0));
    first_ms.push_back(first);
    counts.push_back(points);
    rss_peak = std::max(rss_peak, ServerMemoryMiB(o.latency_server_pid, "VmRSS:"));
  }
  std::vector<double> sorted = ms;
  std::sort(sorted.begin(), sorted.end());
  say("latency: p50 " + std::to_string(Median(ms)) + " ms over " + std::to_string(ms.size()) +
      " calls");
  json out = {{"server", o.latency_server},
              {"session", o.latency_session_id},
              {"calls", ms.size()},
              {"p50_ms", Median(ms)},
              {"p90_ms", sorted[std::min(sorted.size() - 1, sorted.size() * 9 / 10)]},
              {"max_ms", sorted.back()},
              {"p50_first_points_ms", Median(first_ms)},
              {"median_points", Median(std::vector<double>(counts.begin(), counts.end()))},
              {"max_points", *std::max_element(counts.begin(), counts.end())}};
  if (o.latency_server_pid > 0) {
    out["server_rss_before_mib"] = rss_before;
    out["server_rss_max_after_call_mib"] = rss_peak;
  }
  return out;
}

}  // namespace

Result<json> RunVisibilityBench(const VisibilityBenchOptions& o, const Progress& say) {
  json out = {{"benchmark", "visibility"}};
  if (!o.session_dir.empty()) {
    for (bool on_truth : {true, false}) {
      if (on_truth ? !o.on_truth_surface : !o.on_map) continue;
      HAZMAP_ASSIGN_OR_RETURN(json a, Accuracy(o, on_truth, say));
      out[on_truth ? "accuracy_truth_surface" : "accuracy_map"] = a;
    }
  }
  if (!o.latency_server.empty()) {
    HAZMAP_ASSIGN_OR_RETURN(json l, Latency(o, say));
    out["latency"] = l;
  }
  if (!o.speed_session_dir.empty()) {
    HAZMAP_ASSIGN_OR_RETURN(json s, Speed(o, say));
    out["speed"] = s;
  }
  return out;
}

}  // namespace hazmap::bench
