#include "processing/reconstruction/statistical_outliers.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <type_traits>
#include <vector>

#include "processing/core/huge_pages.h"
#include "processing/spatial/k_nearest.h"

namespace hazmap::reconstruction {

Status OutlierOptions::Validate() const {
  if (k < 1 || k > 256 || !(std_ratio > 0) || !(search_radius_m > 0) || statistics_step < 1)
    return InvalidArgument(
        "outliers: k in [1, 256], std_ratio > 0, search_radius_m > 0, statistics_step >= 1");
  return Status::Ok();
}

Result<OutlierStats> RemoveStatisticalOutliers(PointCloud& cloud, const OutlierOptions& o,
                                               const Interrupter& interrupter) {
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  OutlierStats stats;
  stats.points = cloud.size();
  if (cloud.size() < 2) return stats;
  // The threshold from the mean distances (to the k nearest, the missing
  // ones counted at the radius) of every statistics_step-th point, then the
  // points beyond it.
  const size_t step = size_t(o.statistics_step);
  HAZMAP_ASSIGN_OR_RETURN(spatial::KNearestSearch search,
                          spatial::KNearestSearch::Build(cloud, {o.k, o.search_radius_m}));
  HugePageVector<float> mean_dist((cloud.size() + step - 1) / step);
  HAZMAP_RETURN_IF_ERROR(search.MeanDistances(interrupter, mean_dist, step));
  double sum = 0, sum2 = 0;
  for (float m : mean_dist) sum += m, sum2 += double(m) * m;
  const double mean = sum / double(mean_dist.size());
  const double sd = std::sqrt(std::max(0.0, sum2 / double(mean_dist.size()) - mean * mean));
  stats.threshold_m = mean + o.std_ratio * sd;
  stats.sampled = mean_dist.size();
  HugePageVector<uint8_t> beyond(cloud.size());
  if (step == 1)  // every point's mean is known
    for (size_t i = 0; i < cloud.size(); ++i) beyond[i] = mean_dist[i] > stats.threshold_m;
  else
    HAZMAP_RETURN_IF_ERROR(search.MarkMeanBeyond(float(stats.threshold_m), interrupter, beyond));
  // Kept points move down in place, with every attribute the cloud has (no
  // second cloud to allocate), the chunks in parallel: a chunk's points move
  // down within it, but the first few, bound for the chunk before (which may
  // still be reading them), wait in a stash: as many as were removed before
  // the chunk. One chunk after another took 1.7 ms of the bench cloud's
  // outlier removal.
  const size_t n = cloud.size();
  constexpr size_t kChunks = 16;
  auto chunk_begin = [&](size_t c) { return c * n / kChunks; };
  std::array<size_t, kChunks + 1> kept_before{};  // [c]: where chunk c's kept points go
  tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
    for (size_t i = chunk_begin(c); i != chunk_begin(c + 1); ++i) kept_before[c + 1] += !beyond[i];
  });
  for (size_t c = 0; c < kChunks; ++c) kept_before[c + 1] += kept_before[c];
  auto compact = [&](auto& attribute) {
    if (attribute.size() != n) return;
    std::array<std::vector<typename std::decay_t<decltype(attribute)>::value_type>, kChunks> stash;
    tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
      const size_t begin = chunk_begin(c), end = chunk_begin(c + 1);
      size_t i = begin, w = kept_before[c];
      for (; i != end && w < begin; ++i)
        if (!beyond[i]) stash[c].push_back(attribute[i]), ++w;
      for (; i != end; ++i) attribute[w] = attribute[i], w += !beyond[i];  // w <= i
    });
    tbb::parallel_for(size_t{0}, kChunks, [&](size_t c) {
      std::copy(stash[c].begin(), stash[c].end(), attribute.begin() + ptrdiff_t(kept_before[c]));
    });
    attribute.resize(kept_before[kChunks]);
  };
  compact(cloud.intensity), compact(cloud.t_s), compact(cloud.count), compact(cloud.normal);
  compact(cloud.rgb), compact(cloud.label), compact(cloud.label_confidence);
  compact(cloud.xyz_m);
  stats.removed = n - cloud.size();
  interrupter.progress(1.0, std::to_string(stats.removed) + " outliers removed");
  return stats;
}

}  // namespace hazmap::reconstruction
