#include "bench/reconstruction_bench.h"

#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>

#include <open3d/geometry/PointCloud.h>
#include <tbb/task_arena.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <functional>
#include <map>
#include <unordered_map>

#include "eval/metrics.h"
#include "ingest/pcd.h"
#include "ingest/session.h"
#include "processing/core/voxel_key.h"
#include "processing/reconstruction/denoise.h"
#include "processing/reconstruction/deskew.h"
#include "processing/reconstruction/refine.h"
#include "processing/reconstruction/statistical_outliers.h"
#include "sim/truth.h"

namespace hazmap::bench {
namespace {

using nlohmann::json;
using PclCloud = pcl::PointCloud<pcl::PointXYZ>;

struct Session {
  std::vector<std::string> frame_paths;
  std::vector<StampedPose> true_poses;
  sim::Truth truth;
};

Result<Session> Load(const std::filesystem::path& dir) {
  ingest::ValidateOptions vo;
  vo.verify_checksums = false;
  HAZMAP_ASSIGN_OR_RETURN(ingest::SessionInfo info, ingest::ValidateSessionDir(dir, vo));
  Result<sim::Truth> truth = sim::LoadTruth(dir);
  if (!truth.ok()) return truth.status();
  if (truth->trajectory.size() != info.frame_paths.size())
    return FailedPrecondition("truth/trajectory.txt does not match the session's frames");
  return Session{info.frame_paths, truth->trajectory, std::move(truth).value()};
}

// Frame k in its sensor frame, deskewed with the true trajectory.
Result<PointCloud> TrueFrame(const std::filesystem::path& dir, const Session& s,
                             const TrajectoryInterpolator& truth, size_t k) {
  Result<PointCloud> f = ingest::ReadPcd(dir / s.frame_paths[k], s.frame_paths[k]);
  if (!f.ok()) return f.status();
  reconstruction::DeskewFrame(*f, s.true_poses[k].stamp_s, truth);
  return f;
}

PclCloud::Ptr ToPcl(const std::vector<Eigen::Vector3f>& pts, double voxel_m) {
  PclCloud::Ptr c(new PclCloud);
  c->reserve(pts.size());
  for (const auto& p : pts) c->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  if (voxel_m <= 0) return c;
  PclCloud::Ptr out(new PclCloud);
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(c);
  grid.setLeafSize(voxel_m, voxel_m, voxel_m);
  grid.filter(*out);
  return out;
}

// The same guess error for both methods: a fixed size in a direction that turns.
Eigen::Isometry3d Perturbation(int j, double m, double deg) {
  const double a = 2.399963 * j;  // golden angle: directions spread evenly
  const Eigen::Vector3d dir(std::cos(a), std::sin(a), 0.3 * std::cos(0.7 * a));
  const Eigen::Vector3d axis(std::sin(a), 0.3, std::cos(a));
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = m * dir.normalized();
  T.linear() = Eigen::AngleAxisd(deg * M_PI / 180, axis.normalized()).toRotationMatrix();
  return T;
}

struct PoseError {
  double m = 0, deg = 0;
  double along_m = 0;  // signed, along the direction of travel: < 0 lags behind
};
PoseError ErrorOf(const Eigen::Isometry3d& est, const Eigen::Isometry3d& truth,
                  const Eigen::Vector3d& travel = Eigen::Vector3d::Zero()) {
  const Eigen::Isometry3d d = truth.inverse() * est;
  return {d.translation().norm(), Eigen::AngleAxisd(d.rotation()).angle() * 180 / M_PI,
          (est.translation() - truth.translation()).dot(travel)};
}

json Summary(const std::vector<double>& secs, const std::vector<PoseError>& errs) {
  std::vector<double> m, deg;
  double along = 0;
  for (const auto& e : errs) m.push_back(e.m), deg.push_back(e.deg), along += e.along_m;
  return {{"median_ms", 1e3 * Quantile(secs, 0.5)},
          {"p90_ms", 1e3 * Quantile(secs, 0.9)},
          {"median_error_m", Quantile(m, 0.5)},
          {"p90_error_m", Quantile(m, 0.9)},
          {"median_error_deg", Quantile(deg, 0.5)},
          {"p90_error_deg", Quantile(deg, 0.9)},
          // A bias here accumulates frame after frame in the pipeline.
          {"mean_along_track_error_m", errs.empty() ? 0.0 : along / double(errs.size())}};
}

Result<json> Gicp(const ReconstructionBenchOptions& o, const Session& s, const Progress& say) {
  const TrajectoryInterpolator truth(s.true_poses);
  const size_t n = s.frame_paths.size();
  const size_t first = o.first_frame >= 0 ? static_cast<size_t>(o.first_frame) : n / 2;
  if (o.map_frames < 1) return InvalidArgument("reconstruction bench: --map-frames must be >= 1");
  if (first < static_cast<size_t>(o.map_frames) || first + o.gicp_frames > n)
    return InvalidArgument("reconstruction bench: frames " + std::to_string(first) + " + " +
                           std::to_string(o.gicp_frames) + " do not fit the session's " +
                           std::to_string(n) + " frames with " + std::to_string(o.map_frames) +
                           " map frames before them");
  reconstruction::RefineOptions ro;
  ro.map_window_frames = o.map_frames;  // the same target frames as PCL's
  reconstruction::LocalMapRefiner ours(ro);
  // The target is per frame on one core; PCL's GICP runs on one too.
  tbb::task_arena one_core(1);
  std::deque<std::vector<Eigen::Vector3f>> recent;  // the target frames, world frame
  auto add_to_maps = [&](size_t k, const PointCloud& f) {
    const Eigen::Isometry3d& T = s.true_poses[k].T_world_lidar;
    ours.Insert(f, T);
    std::vector<Eigen::Vector3f> w;
    w.reserve(f.size());
    for (const auto& p : f.xyz_m) w.push_back((T * p.cast<double>()).cast<float>());
    recent.push_back(std::move(w));
    if (recent.size() > static_cast<size_t>(o.map_frames)) recent.pop_front();
  };
  for (size_t k = first - o.map_frames; k < first; ++k) {
    HAZMAP_ASSIGN_OR_RETURN(PointCloud f, TrueFrame(o.session_dir, s, truth, k));
    add_to_maps(k, f);
  }
  std::vector<double> ours_s, pcl_s;
  std::vector<PoseError> ours_e, pcl_e, guess_e;
  int ours_rejected = 0, pcl_unconverged = 0;
  for (int j = 0; j < o.gicp_frames; ++j) {
    const size_t k = first + j;
    HAZMAP_ASSIGN_OR_RETURN(PointCloud f, TrueFrame(o.session_dir, s, truth, k));
    const Eigen::Isometry3d& T_true = s.true_poses[k].T_world_lidar;
    const Eigen::Vector3d travel =
        (s.true_poses[std::min(n - 1, k + 1)].T_world_lidar.translation() -
         s.true_poses[k - 1].T_world_lidar.translation())
            .normalized();
    const Eigen::Isometry3d guess = T_true * Perturbation(j, o.perturb_m, o.perturb_deg);
    guess_e.push_back(ErrorOf(guess, T_true));

    auto t0 = Clock::now();
    reconstruction::RefineResult fit;
    one_core.execute([&] { fit = ours.Refine(f, guess); });
    ours_s.push_back(Seconds(t0));
    ours_rejected += !fit.accepted;
    ours_e.push_back(ErrorOf(fit.T_world_lidar, T_true, travel));

    // PCL: the same source voxel size as ours, the target at 5 cm.
    std::vector<Eigen::Vector3f> target_pts;
    for (const auto& w : recent) target_pts.insert(target_pts.end(), w.begin(), w.end());
    PclCloud::Ptr target = ToPcl(target_pts, 0.05);
    PclCloud::Ptr source = ToPcl(f.xyz_m, ro.source_voxel_m);
    pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> gicp;
    gicp.setMaximumIterations(50);
    gicp.setMaxCorrespondenceDistance(1.0);
    gicp.setTransformationEpsilon(1e-6);
    PclCloud aligned;
    t0 = Clock::now();
    gicp.setInputTarget(target);
    gicp.setInputSource(source);
    gicp.align(aligned, guess.matrix().cast<float>());
    pcl_s.push_back(Seconds(t0));
    pcl_unconverged += !gicp.hasConverged();
    Eigen::Isometry3d T_pcl;
    T_pcl.matrix() = gicp.getFinalTransformation().cast<double>();
    pcl_e.push_back(ErrorOf(T_pcl, T_true, travel));
    if (j % 10 == 0)
      say("gicp: frame " + std::to_string(k) + ": ours " + std::to_string(1e3 * ours_s.back()) +
          " ms, " + std::to_string(ours_e.back().m) + " m; PCL " +
          std::to_string(1e3 * pcl_s.back()) + " ms, " + std::to_string(pcl_e.back().m) + " m");
    add_to_maps(k, f);
  }
  json guess_summary = Summary(std::vector<double>(guess_e.size(), 0.0), guess_e);
  guess_summary.erase("median_ms");
  guess_summary.erase("p90_ms");
  return json{{"frames", o.gicp_frames},
              {"first_frame", first},
              {"map_frames", o.map_frames},
              {"points_per_frame", 20000},
              {"guess", guess_summary},
              {"ours", Summary(ours_s, ours_e)},
              {"ours_rejected", ours_rejected},
              {"pcl_gicp", Summary(pcl_s, pcl_e)},
              {"pcl_unconverged", pcl_unconverged},
              {"pcl_target_voxel_m", 0.05},
              {"source_voxel_m", ro.source_voxel_m}};
}

Result<json> Sor(const ReconstructionBenchOptions& o, const Session& s, const Progress& say) {
  const TrajectoryInterpolator truth(s.true_poses);
  const size_t n = s.frame_paths.size();
  const size_t first = o.first_frame >= 0 ? static_cast<size_t>(o.first_frame) : n / 2;
  const size_t last = std::min(n, first + static_cast<size_t>(o.cloud_frames));
  // Outlier flags by (frame, index).
  std::vector<std::vector<uint32_t>> outliers(n);
  for (const sim::PointFlag& f : s.truth.flags)
    if (f.kind == 'o' && f.frame < n) outliers[f.frame].push_back(f.index);
  // The frames as the pipeline accumulates them: centroids of voxel_m cells,
  // each with its count of returns. A cell is an injected outlier when all of
  // its returns are.
  struct Cell {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    uint32_t returns = 0, outliers = 0;
  };
  std::unordered_map<uint64_t, uint32_t> cell_of;
  std::vector<Cell> cells;
  uint64_t returns = 0;
  for (size_t k = first; k < last; ++k) {
    HAZMAP_ASSIGN_OR_RETURN(PointCloud f, TrueFrame(o.session_dir, s, truth, k));
    const Eigen::Isometry3d& T = s.true_poses[k].T_world_lidar;
    std::vector<bool> flagged(f.size(), false);
    for (uint32_t i : outliers[k])
      if (i < f.size()) flagged[i] = true;
    for (size_t i = 0; i < f.size(); ++i) {
      const Eigen::Vector3d w = T * f.xyz_m[i].cast<double>();
      const uint64_t key = o.voxel_m > 0 ? VoxelKeyOf(w, o.voxel_m) : returns;
      auto [it, fresh] = cell_of.try_emplace(key, static_cast<uint32_t>(cells.size()));
      if (fresh) cells.emplace_back();
      Cell& c = cells[it->second];
      c.sum += w, ++c.returns, c.outliers += flagged[i];
      ++returns;
    }
  }
  // Ordered by voxel key, as VoxelAccumulator::Extract orders the pipeline's
  // cloud: neighbours in space lie near each other in memory.
  std::vector<std::pair<uint64_t, uint32_t>> by_key(cell_of.begin(), cell_of.end());
  std::sort(by_key.begin(), by_key.end());
  PointCloud cloud;
  std::vector<bool> is_outlier;
  for (const auto& [key, index] : by_key) {
    const Cell& c = cells[index];
    cloud.xyz_m.push_back((c.sum / c.returns).cast<float>());
    cloud.count.push_back(c.returns);
    is_outlier.push_back(c.outliers == c.returns);
  }
  const size_t points = cloud.size();
  if (points >= (1u << 24)) return InvalidArgument("reconstruction bench: cloud too large");
  // Each point carries its index through our filters in `intensity` (exact below 2^24).
  cloud.intensity.resize(points);
  for (size_t i = 0; i < points; ++i) cloud.intensity[i] = static_cast<float>(i);
  say("sor: " + std::to_string(points) + " points (" + std::to_string(returns) + " returns) from " +
      std::to_string(last - first) + " frames, " +
      std::to_string(std::count(is_outlier.begin(), is_outlier.end(), true)) +
      " injected outliers");

  auto score = [&](const std::vector<bool>& removed) {
    const eval::PrecisionRecall pr = eval::ScoreFlags(is_outlier, removed);
    return json{{"removed", std::count(removed.begin(), removed.end(), true)},
                {"outlier_recall", pr.recall},
                {"outlier_precision", pr.precision}};
  };
  json out = {{"points", points},
              {"returns", returns},
              {"voxel_m", o.voxel_m},
              {"frames", last - first},
              {"injected_outliers", std::count(is_outlier.begin(), is_outlier.end(), true)}};

  // Each method: its run on a fresh copy of the cloud (seconds, and which
  // points it removed).
  struct Run {
    double seconds = 0;
    std::vector<bool> removed;
    json extra;
  };
  // Ours: density-gradient denoising, then statistical outlier removal.
  auto ours = [&]() -> Result<Run> {
    PointCloud c = cloud;
    const auto t0 = Clock::now();
    Result<reconstruction::DenoiseStats> d =
        reconstruction::DenoiseByDensityGradient(c, reconstruction::DenoiseOptions{});
    if (!d.ok()) return d.status();
    const double denoise_s = Seconds(t0);
    Result<reconstruction::OutlierStats> r =
        reconstruction::RemoveStatisticalOutliers(c, reconstruction::OutlierOptions{});
    if (!r.ok()) return r.status();
    Run run{Seconds(t0), std::vector<bool>(points, true), json::object()};
    for (float idx : c.intensity) run.removed[static_cast<size_t>(idx)] = false;
    run.extra = {{"denoise_s", denoise_s}, {"outliers_s", run.seconds - denoise_s}};
    return run;
  };
  // PCL StatisticalOutlierRemoval, k = 16, 2 sigma.
  auto pcl_sor = [&]() -> Result<Run> {
    PclCloud::Ptr c = ToPcl(cloud.xyz_m, 0.0);
    pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor(true);
    sor.setInputCloud(c);
    sor.setMeanK(16);
    sor.setStddevMulThresh(2.0);
    PclCloud kept;
    const auto t0 = Clock::now();
    sor.filter(kept);
    Run run{Seconds(t0), std::vector<bool>(points, false), json::object()};
    for (int i : *sor.getRemovedIndices()) run.removed[static_cast<size_t>(i)] = true;
    return run;
  };
  // Open3D RemoveStatisticalOutliers, 16 neighbours, 2 sigma.
  auto open3d_sor = [&]() -> Result<Run> {
    open3d::geometry::PointCloud c;
    c.points_.reserve(points);
    for (const auto& p : cloud.xyz_m) c.points_.push_back(p.cast<double>());
    const auto t0 = Clock::now();
    auto [kept_cloud, kept] = c.RemoveStatisticalOutliers(16, 2.0);
    Run run{Seconds(t0), std::vector<bool>(points, true), json::object()};
    for (size_t i : kept) run.removed[i] = false;
    return run;
  };
  // The methods take turns, `repeats` rounds: each sees the machine in the
  // same states. The figures are each method's fastest run; the first run
  // of a process also pays for touching fresh memory.
  const std::pair<const char*, std::function<Result<Run>()>> methods[] = {
      {"ours", ours}, {"pcl_sor", pcl_sor}, {"open3d_sor", open3d_sor}};
  std::map<std::string, std::vector<double>> runs_s;
  for (int round = 0; round < o.sor_repeats; ++round)
    for (const auto& [name, method] : methods) {
      HAZMAP_ASSIGN_OR_RETURN(Run run, method());
      std::vector<double>& times = runs_s[name];
      times.push_back(run.seconds);
      say("sor: " + std::string(name) + " " + std::to_string(run.seconds) + " s");
      if (run.seconds > *std::min_element(times.begin(), times.end())) continue;
      json& m = out[name];
      m = score(run.removed);
      m.update(run.extra);
      m["seconds"] = run.seconds;
      m["points_per_s"] = points / run.seconds;
    }
  for (const auto& [name, times] : runs_s) out[name]["runs_s"] = times;
  const double faster = std::max(out["pcl_sor"]["points_per_s"].get<double>(),
                                 out["open3d_sor"]["points_per_s"].get<double>());
  out["ours_over_faster_baseline"] = out["ours"]["points_per_s"].get<double>() / faster;
  return out;
}

}  // namespace

Result<json> RunReconstructionBench(const ReconstructionBenchOptions& o, const Progress& say) {
  if (o.sor && o.sor_repeats < 1)
    return InvalidArgument("reconstruction bench: --sor-repeats must be at least 1");
  HAZMAP_ASSIGN_OR_RETURN(Session s, Load(o.session_dir));
  json out = {{"benchmark", "reconstruction"}, {"session", o.session_dir.string()}};
  if (o.gicp) {
    HAZMAP_ASSIGN_OR_RETURN(json g, Gicp(o, s, say));
    out["gicp"] = g;
  }
  if (o.sor) {
    HAZMAP_ASSIGN_OR_RETURN(json r, Sor(o, s, say));
    out["sor"] = r;
  }
  return out;
}

}  // namespace hazmap::bench
