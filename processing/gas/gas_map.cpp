#include "processing/gas/gas_map.h"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <unordered_map>

#include "processing/core/voxel_key.h"

namespace hazmap::gas {
namespace {

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + long(mid), v.end());
  return v[mid];
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const size_t k = std::min(v.size() - 1, size_t(q * double(v.size())));
  std::nth_element(v.begin(), v.begin() + long(k), v.end());
  return v[k];
}

uint64_t KeyOf(const Eigen::Vector3i& c) { return PackVoxelKey(c.x(), c.y(), c.z()); }

Eigen::Vector3i CellOf(const Eigen::Vector3d& p, double cell_m) {
  return (p / cell_m).array().floor().cast<int>();
}

}  // namespace

double EstimateReadingNoise(const std::vector<double>& value) {
  // var(r[i-1] - 2r[i] + r[i+1]) = 6σ² for white noise. Only the cleaner half
  // of the readings: noise grows with concentration.
  const double median = Median(value);
  std::vector<double> d2;
  for (size_t i = 1; i + 1 < value.size(); ++i)
    if (value[i] <= median) d2.push_back(std::abs(value[i - 1] - 2 * value[i] + value[i + 1]));
  return 1.4826 * Median(d2) / std::sqrt(6.0);
}

LagCompensated CompensateLag(const std::vector<double>& stamp_s, const std::vector<double>& value,
                             const LagOptions& o) {
  const size_t n = std::min(stamp_s.size(), value.size());
  const double tau_s = o.t90_s / std::log(10.0);
  const double sigma = std::max(o.smoothing_sigma_s, 1e-3), reach = 3.0 * sigma;
  LagCompensated result;
  std::vector<double>& out = result.value;
  out.resize(n);
  std::vector<double> gains;
  size_t lo = 0;
  for (size_t j = 0; j < n; ++j) {
    // Gaussian-weighted local line through the readings around t_j: its value
    // is the smoothed reading, its slope the derivative.
    while (stamp_s[lo] < stamp_s[j] - reach) ++lo;
    double sw = 0, st = 0, sy = 0, stt = 0, sty = 0;
    for (size_t i = lo; i < n && stamp_s[i] <= stamp_s[j] + reach; ++i) {
      const double t = stamp_s[i] - stamp_s[j];
      const double w = std::exp(-0.5 * t * t / (sigma * sigma));
      sw += w, st += w * t, sy += w * value[i], stt += w * t * t, sty += w * t * value[i];
    }
    const double det = sw * stt - st * st;
    double level = sy / sw, slope = 0;
    if (det > 1e-12 * sw * sw) {
      slope = (sw * sty - st * sy) / det;
      level = (sy - slope * st) / sw;
    }
    out[j] = std::max(0.0, level + tau_s * slope);
    // The output is Σ a_i y_i; its noise gain is |a|.
    double a2 = 0;
    for (size_t i = lo; i < n && stamp_s[i] <= stamp_s[j] + reach; ++i) {
      const double t = stamp_s[i] - stamp_s[j];
      const double w = std::exp(-0.5 * t * t / (sigma * sigma));
      const double a =
          det > 1e-12 * sw * sw ? w * ((stt - st * t) + tau_s * (sw * t - st)) / det : w / sw;
      a2 += a * a;
    }
    gains.push_back(std::sqrt(a2));
  }
  result.noise_gain = gains.empty() ? 1.0 : Median(gains);
  return result;
}

void WallGrid::Insert(const std::vector<Eigen::Vector3f>& points_world_m) {
  voxels_.reserve(voxels_.size() + points_world_m.size() / 8);
  for (const Eigen::Vector3f& p : points_world_m) voxels_.insert(VoxelKeyOf(p, voxel_m_));
}

bool WallGrid::Occupied(const Eigen::Vector3d& p_m) const {
  return voxels_.count(VoxelKeyOf(p_m, voxel_m_)) != 0;
}

bool WallGrid::Blocked(const Eigen::Vector3d& a_m, const Eigen::Vector3d& b_m) const {
  if (voxels_.empty()) return false;
  // Amanatides-Woo traversal of the voxels the segment crosses.
  const Eigen::Vector3d a = a_m / voxel_m_, b = b_m / voxel_m_, d = b - a;
  Eigen::Vector3i cur = a.array().floor().cast<int>(), end = b.array().floor().cast<int>();
  Eigen::Vector3i step;
  Eigen::Vector3d t_max, t_delta;
  for (int k = 0; k < 3; ++k) {
    step[k] = d[k] > 0 ? 1 : (d[k] < 0 ? -1 : 0);
    t_delta[k] = step[k] != 0 ? 1.0 / std::abs(d[k]) : 1e300;
    const double next = step[k] > 0 ? std::floor(a[k]) + 1.0 : std::floor(a[k]);
    t_max[k] = step[k] != 0 ? (next - a[k]) / d[k] : 1e300;
  }
  const int max_steps = (end - cur).cwiseAbs().sum() + 3;
  for (int s = 0; s < max_steps && cur != end; ++s) {
    int k = 0;
    if (t_max[1] < t_max[k]) k = 1;
    if (t_max[2] < t_max[k]) k = 2;
    if (t_max[k] > 1.0) break;
    cur[k] += step[k];
    t_max[k] += t_delta[k];
    if (cur == end) break;
    if (voxels_.count(PackVoxelKey(cur.x(), cur.y(), cur.z()))) return true;
  }
  return false;
}

Result<GasKernel> GasKernel::Build(const std::vector<Eigen::Vector3d>& positions,
                                   const WallGrid* walls, const GasMapOptions& o,
                                   const Interrupter& interrupter) {
  if (!(o.cell_m > 0) || !(o.kernel_sigma_m > 0) || !(o.kernel_reach_sigmas > 0) ||
      !(o.confidence_weight > 0))
    return InvalidArgument(
        "gas map: cell_m, kernel_sigma_m, kernel_reach_sigmas and confidence_weight must be > 0");
  for (size_t i = 0; i < positions.size(); ++i)
    if (!positions[i].allFinite())
      return InvalidArgument("gas map: reading " + std::to_string(i) + " has no finite position");
  GasKernel k;
  k.options_ = o;
  k.positions_ = positions;
  const double reach = o.kernel_reach_sigmas * o.kernel_sigma_m;
  const int r = int(std::ceil(reach / o.cell_m));
  const bool block = o.walls_block && walls && o.method == GasMethod::kKernelDmv;
  struct Pair {
    uint64_t cell;
    uint32_t reading;
    float weight;
  };
  tbb::enumerable_thread_specific<std::vector<Pair>> local;
  std::atomic<size_t> done{0};
  std::atomic<bool> stop{false};
  tbb::parallel_for(size_t(0), positions.size(), [&](size_t i) {
    if (stop) return;
    const Eigen::Vector3d& p = positions[i];
    const Eigen::Vector3i c0 = CellOf(p, o.cell_m);
    std::vector<Pair>& out = local.local();
    for (int dz = -r; dz <= r; ++dz)
      for (int dy = -r; dy <= r; ++dy)
        for (int dx = -r; dx <= r; ++dx) {
          const Eigen::Vector3i c = c0 + Eigen::Vector3i(dx, dy, dz);
          const Eigen::Vector3d center = (c.cast<double>().array() + 0.5) * o.cell_m;
          const double d2 = (center - p).squaredNorm();
          if (d2 > reach * reach) continue;
          if (block && walls->Blocked(p, center)) continue;
          out.push_back({KeyOf(c), uint32_t(i),
                         float(std::exp(-0.5 * d2 / (o.kernel_sigma_m * o.kernel_sigma_m)))});
        }
    const size_t n = ++done;
    if (n % 64 == 0) {
      if (interrupter.cancelled()) stop = true;
      interrupter.progress(double(n) / double(positions.size()),
                           "kernel of reading " + std::to_string(n));
    }
  });
  if (stop) return Cancelled("gas mapping cancelled");
  std::vector<Pair> pairs;
  for (std::vector<Pair>& v : local) pairs.insert(pairs.end(), v.begin(), v.end());
  std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) {
    return a.cell != b.cell ? a.cell < b.cell : a.reading < b.reading;
  });
  std::unordered_map<uint64_t, int32_t> index;
  for (const Pair& q : pairs) {
    if (k.cells_.empty() || KeyOf(k.cells_.back()) != q.cell) {
      int64_t x, y, z;
      UnpackVoxelKey(q.cell, &x, &y, &z);
      index[q.cell] = int32_t(k.cells_.size());
      k.cells_.emplace_back(int(x), int(y), int(z));
      k.first_pair_.push_back(uint32_t(k.pair_reading_.size()));
    }
    k.pair_reading_.push_back(q.reading);
    k.pair_weight_.push_back(q.weight);
  }
  k.first_pair_.push_back(uint32_t(k.pair_reading_.size()));
  k.reading_cell_.resize(positions.size(), -1);
  for (size_t i = 0; i < positions.size(); ++i)
    if (auto it = index.find(KeyOf(CellOf(positions[i], o.cell_m))); it != index.end())
      k.reading_cell_[i] = it->second;
  return k;
}

GasMap GasKernel::Map(const std::string& species, const std::vector<double>& values,
                      double noise) const {
  GasMap m;
  m.species = species;
  m.cell_m = options_.cell_m;
  m.cells = cells_;
  m.noise = std::isfinite(noise) ? noise : EstimateReadingNoise(values);
  m.background = Quantile(values, 0.05) + 1.645 * m.noise;
  double v0 = 0;
  for (double v : values) v0 += (v - m.background) * (v - m.background);
  v0 /= double(std::max<size_t>(1, values.size()));
  const size_t n = cells_.size();
  m.mean.resize(n);
  m.variance.resize(n);
  m.confidence.resize(n);
  const double s2 = options_.confidence_weight * options_.confidence_weight;
  // The ship-mapping paper's rule for "the sensor detected gas".
  const double seed_detection =
      m.background + std::max(options_.seed_detection_noise_multiple * m.noise,
                              options_.seed_detection_min_excess);
  std::vector<double> omega(n);
  tbb::parallel_for(size_t(0), n, [&](size_t c) {
    double w_sum = 0, wr = 0;
    for (uint32_t p = first_pair_[c]; p < first_pair_[c + 1]; ++p) {
      const double r = values[pair_reading_[p]];
      w_sum += pair_weight_[p];
      wr += pair_weight_[p] * (options_.method == GasMethod::kSeedWeights
                                   ? (r > seed_detection ? r - m.background : 0.0)
                                   : r);
    }
    omega[c] = w_sum;
    const double alpha = 1.0 - std::exp(-w_sum * w_sum / s2);
    m.confidence[c] = float(alpha);
    if (options_.method == GasMethod::kSeedWeights) {
      m.mean[c] = float(wr);
      m.variance[c] = 0;
    } else {
      m.mean[c] = float(alpha * wr / w_sum + (1.0 - alpha) * m.background);
    }
  });
  if (options_.method == GasMethod::kSeedWeights) return m;
  // Variance: the kernel-weighted squared residuals of the readings against
  // the mean at their own cells.
  std::vector<double> residual2(values.size(), v0);
  for (size_t i = 0; i < values.size(); ++i)
    if (reading_cell_[i] >= 0) {
      const double e = values[i] - m.mean[size_t(reading_cell_[i])];
      residual2[i] = e * e;
    }
  tbb::parallel_for(size_t(0), n, [&](size_t c) {
    double wv = 0;
    for (uint32_t p = first_pair_[c]; p < first_pair_[c + 1]; ++p)
      wv += pair_weight_[p] * residual2[pair_reading_[p]];
    const double alpha = m.confidence[c];
    m.variance[c] = float(alpha * wv / omega[c] + (1.0 - alpha) * v0);
  });
  return m;
}

GasMapSampler::GasMapSampler(const GasMap& map) : map_(map) {
  index_.reserve(map.size());
  for (size_t i = 0; i < map.size(); ++i) index_.emplace(KeyOf(map.cells[i]), uint32_t(i));
}

GasMapSampler::Sample GasMapSampler::At(const Eigen::Vector3d& p) const {
  const Eigen::Vector3d u = p / map_.cell_m - Eigen::Vector3d::Constant(0.5);
  const Eigen::Vector3d base = u.array().floor();
  const Eigen::Vector3d f = u - base;
  const Eigen::Vector3i b = base.cast<int>();
  double mean = 0, variance = 0, confidence = 0;
  for (int corner = 0; corner < 8; ++corner) {
    const Eigen::Vector3i c = b + Eigen::Vector3i(corner & 1, (corner >> 1) & 1, corner >> 2);
    const double w = (corner & 1 ? f.x() : 1 - f.x()) * ((corner >> 1) & 1 ? f.y() : 1 - f.y()) *
                     (corner >> 2 ? f.z() : 1 - f.z());
    if (auto it = index_.find(KeyOf(c)); it != index_.end()) {
      mean += w * map_.mean[it->second];
      variance += w * map_.variance[it->second];
      confidence += w * map_.confidence[it->second];
    } else {
      mean += w * map_.background;
      variance += w * map_.noise * map_.noise;
    }
  }
  return {float(mean), float(variance), float(confidence)};
}

namespace {

struct SourceFit {
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
  double uncertainty_m = 0, value = 0;
  bool ok = false;
};

// Grid search over source positions (one horizontal layer at the readings'
// height: readings from one height do not tell a source's height) and plume
// lengths of the model r = b + A exp(-|p - s|² / 2L²), with b and A >= 0 by
// weighted least squares for each. The posterior over positions gives the
// spread.
SourceFit FitSource(const Eigen::Vector3d& peak_m, const std::vector<Eigen::Vector3d>& positions,
                    const std::vector<double>& values, const std::vector<uint32_t>& use,
                    const WallGrid* walls, double noise, const HotspotOptions& o) {
  SourceFit fit;
  if (use.size() < 4) return fit;
  double z = 0;
  for (uint32_t i : use) z += positions[i].z();
  z /= double(use.size());
  std::vector<double> w(use.size());
  for (size_t j = 0; j < use.size(); ++j) {
    const double sd = std::max(noise, 0.05) + o.noise_relative * std::abs(values[use[j]]);
    w[j] = 1.0 / (sd * sd);
  }
  // Plume lengths 0.5 .. 4 m in steps of 10 %.
  std::vector<double> lengths_m;
  for (double L = 0.5; L <= 4.0; L *= 1.1) lengths_m.push_back(L);
  struct Candidate {
    Eigen::Vector3d s;
    double sse, value;
  };
  std::vector<Candidate> candidates;
  const int r = int(std::ceil(o.fit_radius_m / o.fit_step_m));
  const Eigen::Vector3d center(peak_m.x(), peak_m.y(), z);
  for (int iy = -r; iy <= r; ++iy)
    for (int ix = -r; ix <= r; ++ix) {
      const Eigen::Vector3d s = center + o.fit_step_m * Eigen::Vector3d(ix, iy, 0);
      if ((s - center).norm() > o.fit_radius_m) continue;
      if (walls && (walls->Occupied(s) || walls->Blocked(s, peak_m))) continue;
      double best = 1e300, best_value = 0;
      for (double L : lengths_m) {
        // Normal equations of min Σ w (r - b - A f)².
        double sw = 0, sf = 0, sff = 0, sr = 0, sfr = 0, srr = 0;
        for (size_t j = 0; j < use.size(); ++j) {
          const double f = std::exp(-0.5 * (positions[use[j]] - s).squaredNorm() / (L * L));
          const double v = values[use[j]];
          sw += w[j], sf += w[j] * f, sff += w[j] * f * f;
          sr += w[j] * v, sfr += w[j] * f * v, srr += w[j] * v * v;
        }
        const double det = sw * sff - sf * sf;
        double A = det > 1e-12 ? (sw * sfr - sf * sr) / det : 0.0;
        // Both terms are concentrations: A >= 0, b >= 0.
        double b;
        if (A <= 0) {
          A = 0;
          b = sr / sw;
        } else {
          b = (sr - A * sf) / sw;
          if (b < 0) b = 0, A = std::max(0.0, sfr / sff);
        }
        const double sse =
            srr - 2 * b * sr - 2 * A * sfr + b * b * sw + 2 * A * b * sf + A * A * sff;
        if (sse < best) best = sse, best_value = b + A;
      }
      candidates.push_back({s, best, best_value});
    }
  if (candidates.empty()) return fit;
  const auto best =
      std::min_element(candidates.begin(), candidates.end(),
                       [](const Candidate& a, const Candidate& b) { return a.sse < b.sse; });
  // When the best fit's residuals exceed the assumed noise (reduced χ² > 1:
  // the plume model explains the readings only roughly), widen the posterior
  // by that factor rather than trust the assumed noise.
  const double scale = std::max(1.0, best->sse / double(std::max<size_t>(1, use.size() - 4)));
  double p_sum = 0, spread = 0;
  for (const Candidate& c : candidates) {
    const double p = std::exp(-0.5 * (c.sse - best->sse) / scale);
    p_sum += p;
    spread += p * (c.s - best->s).squaredNorm();
  }
  fit.position_m = best->s;
  fit.value = best->value;
  fit.uncertainty_m = std::sqrt(spread / p_sum);
  fit.ok = true;
  return fit;
}

}  // namespace

Status GasMapOptions::Validate() const {
  if (!(cell_m > 0) || !(kernel_sigma_m > 0) || !(kernel_reach_sigmas > 0))
    return InvalidArgument(
        "gas map: gas_cell_m, gas_kernel_sigma_m and the kernel's reach must be > 0");
  if (!(confidence_weight > 0)) return InvalidArgument("gas map: confidence_weight must be > 0");
  return Status::Ok();
}

Status HotspotOptions::Validate() const {
  if (!(min_volume_m3 >= 0) || !(fit_radius_m > 0) || !(fit_step_m > 0))
    return InvalidArgument("hotspots: min_volume_m3 >= 0, fit_radius_m > 0, fit_step_m > 0");
  return Status::Ok();
}

Result<std::vector<GasHotspot>> FindHotspots(const GasMap& map,
                                             const std::vector<Eigen::Vector3d>& positions,
                                             const std::vector<double>& values,
                                             const WallGrid* walls, const HotspotOptions& o) {
  if (positions.size() != values.size())
    return InvalidArgument("hotspots: " + std::to_string(positions.size()) + " positions for " +
                           std::to_string(values.size()) + " readings");
  HAZMAP_RETURN_IF_ERROR(o.Validate());
  const double threshold =
      std::isfinite(o.threshold)
          ? o.threshold
          : map.background + std::max(o.relative_threshold * map.noise, o.min_excess);
  std::unordered_map<uint64_t, uint32_t> hot;
  for (size_t c = 0; c < map.size(); ++c)
    if (map.mean[c] > threshold && map.confidence[c] >= o.min_confidence)
      hot.emplace(KeyOf(map.cells[c]), uint32_t(c));
  std::vector<GasHotspot> out;
  std::unordered_set<uint64_t> seen;
  const double cell3 = map.cell_m * map.cell_m * map.cell_m;
  for (size_t c = 0; c < map.size(); ++c) {
    const uint64_t key = KeyOf(map.cells[c]);
    if (!hot.count(key) || seen.count(key)) continue;
    std::vector<uint32_t> component, stack = {uint32_t(c)};
    seen.insert(key);
    while (!stack.empty()) {
      const uint32_t i = stack.back();
      stack.pop_back();
      component.push_back(i);
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const Eigen::Vector3i n = map.cells[i] + Eigen::Vector3i(dx, dy, dz);
            const uint64_t nk = KeyOf(n);
            auto it = hot.find(nk);
            if (it == hot.end() || !seen.insert(nk).second) continue;
            stack.push_back(it->second);
          }
    }
    GasHotspot h;
    h.species = map.species;
    h.threshold = threshold;
    h.cell_count = uint32_t(component.size());
    h.volume_m3 = double(component.size()) * cell3;
    if (h.volume_m3 < o.min_volume_m3) continue;
    uint32_t peak = component[0];
    h.lo_m = Eigen::Vector3d::Constant(1e300);
    h.hi_m = Eigen::Vector3d::Constant(-1e300);
    for (uint32_t i : component) {
      if (map.mean[i] > map.mean[peak]) peak = i;
      h.mean_value += map.mean[i];
      const Eigen::Vector3d center = map.Center(i);
      h.centroid_m += center;
      h.lo_m = h.lo_m.cwiseMin((center.array() - 0.5 * map.cell_m).matrix());
      h.hi_m = h.hi_m.cwiseMax((center.array() + 0.5 * map.cell_m).matrix());
    }
    h.mean_value /= double(component.size());
    h.centroid_m /= double(component.size());
    h.peak_value = map.mean[peak];
    h.peak_cell_m = map.Center(peak);
    // Readings that saw this region: not behind a wall from the hottest cell,
    // within the fit radius (supporting it when hot) or twice that (the fit's
    // view of the plume's tail).
    std::vector<uint32_t> near;
    for (size_t i = 0; i < positions.size(); ++i) {
      const double d = (positions[i] - h.peak_cell_m).norm();
      if (d > 2 * o.fit_radius_m || (walls && walls->Blocked(positions[i], h.peak_cell_m)))
        continue;
      near.push_back(uint32_t(i));
      if (d <= o.fit_radius_m && values[i] > threshold) h.readings.push_back(uint32_t(i));
    }
    h.source_m = h.peak_cell_m;
    h.source_value = h.peak_value;
    h.source_uncertainty_m = map.cell_m;
    if (o.fit_source) {
      const SourceFit fit = FitSource(h.peak_cell_m, positions, values, near, walls, map.noise, o);
      if (fit.ok) {
        h.source_m = fit.position_m;
        h.source_value = fit.value;
        h.source_uncertainty_m = fit.uncertainty_m;
      }
    }
    h.confidence = map.confidence[peak] * (1.0 - std::pow(0.5, double(h.readings.size())));
    out.push_back(std::move(h));
  }
  std::sort(out.begin(), out.end(),
            [](const GasHotspot& a, const GasHotspot& b) { return a.peak_value > b.peak_value; });
  // Regions a sparse walk splits (the kernel does not reach across a wide
  // room) but whose plumes come from one place are one hotspot.
  std::vector<GasHotspot> merged;
  for (GasHotspot& h : out) {
    GasHotspot* same = nullptr;
    for (GasHotspot& m : merged)
      if ((m.source_m - h.source_m).norm() <=
          std::max(2.0 * map.cell_m, m.source_uncertainty_m + h.source_uncertainty_m))
        same = &m;
    if (!same) {
      merged.push_back(std::move(h));
      continue;
    }
    const double n0 = same->cell_count, n1 = h.cell_count;
    same->centroid_m = (n0 * same->centroid_m + n1 * h.centroid_m) / (n0 + n1);
    same->mean_value = (n0 * same->mean_value + n1 * h.mean_value) / (n0 + n1);
    same->cell_count += h.cell_count;
    same->volume_m3 += h.volume_m3;
    same->lo_m = same->lo_m.cwiseMin(h.lo_m);
    same->hi_m = same->hi_m.cwiseMax(h.hi_m);
    std::vector<uint32_t> readings = same->readings;
    readings.insert(readings.end(), h.readings.begin(), h.readings.end());
    std::sort(readings.begin(), readings.end());
    readings.erase(std::unique(readings.begin(), readings.end()), readings.end());
    same->readings = std::move(readings);
    same->confidence = std::max(same->confidence, h.confidence);
  }
  return merged;
}

}  // namespace hazmap::gas
