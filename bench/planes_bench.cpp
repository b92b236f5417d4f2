#include "bench/planes_bench.h"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <unordered_map>

#include "pipeline/process_session.h"
#include "processing/core/voxel_key.h"
#include "storage/point_grid.h"

namespace hazmap::bench {
namespace {

using nlohmann::json;

// Running moments of the points of one patch.
struct Moments {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  Eigen::Matrix3d outer = Eigen::Matrix3d::Zero();
  uint64_t n = 0;
  void Add(const Eigen::Vector3d& p) { sum += p, outer += p * p.transpose(), ++n; }
  // Eigenvalues of the covariance, ascending: l0 is the mean squared distance
  // to the best-fit plane.
  Eigen::Vector3d Eigenvalues() const {
    const Eigen::Vector3d mean = sum / double(n);
    const Eigen::Matrix3d cov = outer / double(n) - mean * mean.transpose();
    return Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov, Eigen::EigenvaluesOnly)
        .eigenvalues()
        .cwiseMax(0.0);
  }
};

Result<std::unordered_map<uint64_t, Moments>> PatchesOf(const std::filesystem::path& grid_file,
                                                        double patch_m) {
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid,
                          storage::PointGrid::Open(grid_file));
  std::unordered_map<uint64_t, Moments> patches;
  const Region everything =
      *Region::FromAxisAligned({Eigen::Vector3d::Constant(-1e6), Eigen::Vector3d::Constant(1e6)});
  grid->VisitRegion(everything, 1 << 16, UINT64_MAX, [&](const PointCloud& c) {
    for (const auto& p : c.xyz_m) patches[VoxelKeyOf(p, patch_m)].Add(p.cast<double>());
    return true;
  });
  return patches;
}

}  // namespace

Result<json> RunPlanesBench(const PlanesBenchOptions& o, const Progress& say) {
  json maps = json::array();
  for (const std::filesystem::path& dir : o.map_dirs) {
    Result<std::unordered_map<uint64_t, Moments>> raw =
        PatchesOf(dir / pipeline::kRawPointsGrid, o.patch_m);
    if (!raw.ok()) return raw.status();
    Result<std::unordered_map<uint64_t, Moments>> done =
        PatchesOf(dir / pipeline::kPointsGrid, o.patch_m);
    if (!done.ok()) return done.status();
    std::vector<double> before, after, ratio;
    for (const auto& [key, m] : *raw) {
      if (m.n < static_cast<uint64_t>(o.min_points)) continue;
      const Eigen::Vector3d l = m.Eigenvalues();
      if (std::sqrt(l[1]) < o.min_extent_m || std::sqrt(l[0]) > o.max_thickness * std::sqrt(l[1]))
        continue;
      const auto it = done->find(key);
      if (it == done->end() || it->second.n < static_cast<uint64_t>(o.min_points) / 2) continue;
      const double b = std::sqrt(l[0]), a = std::sqrt(it->second.Eigenvalues()[0]);
      before.push_back(b), after.push_back(a), ratio.push_back(a / b);
    }
    say("planes: " + dir.string() + ": " + std::to_string(before.size()) + " planar patches");
    maps.push_back({{"map", dir.string()},
                    {"patches", before.size()},
                    {"median_rms_raw_m", Median(before)},
                    {"median_rms_denoised_m", Median(after)},
                    {"median_ratio", Median(ratio)},
                    {"patches_improved_share",
                     before.empty() ? 0.0
                                    : double(std::count_if(ratio.begin(), ratio.end(),
                                                           [](double r) { return r < 1.0; })) /
                                          double(ratio.size())}});
  }
  return json{{"benchmark", "planes"},
              {"patch_m", o.patch_m},
              {"max_thickness", o.max_thickness},
              {"maps", maps}};
}

}  // namespace hazmap::bench
