#include "processing/fusion/label_map.h"

#include <tbb/parallel_sort.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <unordered_map>

#include "processing/core/voxel_key.h"

namespace hazmap::fusion {
namespace {

// Union-find with path halving; the smaller index becomes the root.
struct DisjointSets {
  std::vector<uint32_t> parent;
  explicit DisjointSets(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
  uint32_t Find(uint32_t i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  }
  void Join(uint32_t a, uint32_t b) {
    a = Find(a);
    b = Find(b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    parent[a] = b;
  }
};

constexpr uint64_t kRowShift = 21;  // a key >> 21 is its (y, z) row

}  // namespace

Status LabelMapOptions::Validate() const {
  if (!(voxel_m >= 0.005 && voxel_m <= 1.0))
    return InvalidArgument("label_voxel_m must be in 0.005 .. 1 m");
  if (views_per_voxel < 1 || views_per_voxel > 16)
    return InvalidArgument("labels: views_per_voxel must be in 1 .. 16");
  return Status::Ok();
}

Result<PointVoxels> VoxelizePoints(const PointCloud& cloud, double voxel_m) {
  if (!(voxel_m > 0) || !std::isfinite(voxel_m))
    return InvalidArgument("label voxel must be > 0 m, got " + std::to_string(voxel_m));
  PointVoxels out;
  out.voxel_m = voxel_m;
  std::vector<std::pair<uint64_t, uint32_t>> keyed(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3f& p = cloud.xyz_m[i];
    for (int a = 0; a < 3; ++a)
      if (!InVoxelKeyRange(int64_t(std::floor(p[a] / voxel_m))))
        return InvalidArgument("point " + std::to_string(i) + " lies outside the label grid's " +
                               "range (±" + std::to_string(double(kVoxelKeyHalf) * voxel_m) +
                               " m)");
    keyed[i] = {VoxelKeyOf(p, voxel_m), uint32_t(i)};
  }
  tbb::parallel_sort(keyed.begin(), keyed.end());
  out.point_voxel.resize(cloud.size());
  for (size_t i = 0; i < keyed.size(); ++i) {
    if (out.keys.empty() || out.keys.back() != keyed[i].first) out.keys.push_back(keyed[i].first);
    out.point_voxel[keyed[i].second] = uint32_t(out.keys.size() - 1);
  }
  return out;
}

VoxelViews::VoxelViews(const PointCloud& cloud, const PointVoxels& voxels, int per_voxel,
                       double best_distance_m, double distance_falloff_m)
    : cloud_(cloud),
      voxels_(voxels),
      per_voxel_(std::clamp(per_voxel, 1, 16)),
      best_m_(best_distance_m),
      falloff_m_(distance_falloff_m),
      image_(voxels.keys.size() * size_t(per_voxel_), -1),
      score_(voxels.keys.size() * size_t(per_voxel_), 0.f),
      seen_(voxels.keys.size(), 0) {}

void VoxelViews::Add(int32_t image, const CameraModel& camera,
                     const Eigen::Isometry3d& T_world_camera,
                     const std::vector<uint32_t>& visible) {
  const Eigen::Isometry3d T_camera_world = T_world_camera.inverse();
  const Eigen::Vector3d camera_m = T_world_camera.translation();
  touched_.clear();
  for (uint32_t i : visible) {
    const uint32_t v = voxels_.point_voxel[i];
    if (seen_[v] == 0) touched_.push_back(v);
    if (seen_[v] < UINT16_MAX) ++seen_[v];
  }
  for (uint32_t v : touched_) {
    // The voxel's first visible point stands for its distance.
    int64_t x, y, z;
    UnpackVoxelKey(voxels_.keys[v], &x, &y, &z);
    const Eigen::Vector3d c =
        (Eigen::Vector3d(double(x), double(y), double(z)) + Eigen::Vector3d::Constant(0.5)) *
        voxels_.voxel_m;
    const Eigen::Vector3d c_camera = T_camera_world * c;
    if (!(c_camera.z() > 0.05) || !camera.Project(c_camera)) {
      seen_[v] = 0;
      continue;
    }
    const double d = (c - camera_m).norm();
    const double w_dist =
        std::clamp((1.0 - std::abs(d - best_m_) / falloff_m_) * 0.9 + 0.1, 0.0, 1.0);
    const float score = float(seen_[v] * w_dist);
    seen_[v] = 0;
    int32_t* img = &image_[size_t(v) * size_t(per_voxel_)];
    float* sc = &score_[size_t(v) * size_t(per_voxel_)];
    // Insert into the sorted slots, dropping the weakest.
    int k = per_voxel_ - 1;
    if (img[k] >= 0 && sc[k] >= score) continue;
    while (k > 0 && (img[k - 1] < 0 || sc[k - 1] < score)) {
      img[k] = img[k - 1];
      sc[k] = sc[k - 1];
      --k;
    }
    img[k] = image;
    sc[k] = score;
  }
}

Eigen::Vector3d LabelMap::Center(const LabelVoxel& v) const {
  int64_t x, y, z;
  UnpackVoxelKey(v.key, &x, &y, &z);
  return (Eigen::Vector3d(double(x), double(y), double(z)) + Eigen::Vector3d::Constant(0.5)) *
         voxel_m;
}

Result<LabelMap> BuildLabelMap(const PointCloud& cloud, const PointVoxels& voxels,
                               std::vector<int32_t> views, const LabelMapOptions& options,
                               const Interrupter& interrupter) {
  if (voxels.point_voxel.size() != cloud.size())
    return InvalidArgument("the voxels were built from another cloud");
  if (!views.empty() &&
      views.size() != voxels.keys.size() * size_t(std::clamp(options.views_per_voxel, 1, 16)))
    return InvalidArgument("evidence views do not match the voxels");
  LabelMap map;
  map.voxel_m = voxels.voxel_m;
  map.voxels.resize(voxels.keys.size());
  // Per voxel: up to 4 classes with point counts and confidence sums; more
  // classes than that in 5 cm are noise, the weakest slot is replaced.
  struct Tally {
    uint16_t label[4] = {0, 0, 0, 0};
    uint32_t count[4] = {0, 0, 0, 0};
    float conf[4] = {0, 0, 0, 0};
    uint32_t rgb[3] = {0, 0, 0};
    uint32_t coloured = 0;
  };
  std::vector<Tally> tally(voxels.keys.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    const uint32_t v = voxels.point_voxel[i];
    LabelVoxel& out = map.voxels[v];
    Tally& t = tally[v];
    ++out.points;
    if (cloud.has_rgb() && (cloud.rgb[i][0] | cloud.rgb[i][1] | cloud.rgb[i][2])) {
      for (int c = 0; c < 3; ++c) t.rgb[c] += cloud.rgb[i][c];
      ++t.coloured;
    }
    if (!cloud.has_label() || cloud.label[i] == 0) continue;
    const uint16_t l = cloud.label[i];
    const float conf = cloud.label_confidence.empty() ? 1.f : cloud.label_confidence[i];
    int slot = -1, weakest = 0;
    for (int s = 0; s < 4; ++s) {
      if (t.label[s] == l) slot = s;
      if (t.count[s] < t.count[weakest]) weakest = s;
    }
    if (slot < 0) {
      slot = weakest;
      t.label[slot] = l;
      t.count[slot] = 0;
      t.conf[slot] = 0;
    }
    ++t.count[slot];
    t.conf[slot] += conf;
  }
  if (interrupter.cancelled()) return Cancelled("label map cancelled");
  for (size_t v = 0; v < map.voxels.size(); ++v) {
    LabelVoxel& out = map.voxels[v];
    const Tally& t = tally[v];
    out.key = voxels.keys[v];
    out.rgb = {0, 0, 0};
    if (t.coloured > 0)
      for (int c = 0; c < 3; ++c) out.rgb[c] = uint8_t((t.rgb[c] + t.coloured / 2) / t.coloured);
    int best = 0;
    for (int s = 1; s < 4; ++s)
      if (t.count[s] > t.count[best] || (t.count[s] == t.count[best] && t.conf[s] > t.conf[best]))
        best = s;
    if (t.count[best] > 0) {
      out.label = t.label[best];
      out.label_points = t.count[best];
      out.confidence = t.conf[best] / float(t.count[best]);
    }
  }
  tally = {};
  if (!views.empty()) {
    map.views_per_voxel = std::clamp(options.views_per_voxel, 1, 16);
    map.views = std::move(views);
  }
  interrupter.progress(0.5, "instances");
  FindInstances(map, options.min_instance_voxels);
  interrupter.progress(1.0, std::to_string(map.instances.size()) + " instances");
  return map;
}

void FindInstances(LabelMap& map, uint32_t min_instance_voxels) {
  const size_t n = map.voxels.size();
  // Rows of equal (y, z) are contiguous runs of ascending x.
  std::unordered_map<uint64_t, std::pair<uint32_t, uint32_t>> rows;
  for (size_t i = 0; i < n;) {
    size_t j = i;
    const uint64_t row = map.voxels[i].key >> kRowShift;
    while (j < n && (map.voxels[j].key >> kRowShift) == row) ++j;
    rows[row] = {uint32_t(i), uint32_t(j)};
    i = j;
  }
  auto x_of = [&](size_t i) { return int64_t(map.voxels[i].key & 0x1FFFFF); };
  DisjointSets sets(n);
  for (const auto& [row, range] : rows) {
    const int64_t y = int64_t(row & 0x1FFFFF), z = int64_t(row >> kRowShift);
    // The half of the 26-neighbourhood that comes before in key order: rows
    // (dz, dy) = (-1, *), (0, -1), and the previous voxel of this row.
    for (const auto& [dz, dy] : {std::pair{-1, -1}, {-1, 0}, {-1, 1}, {0, -1}}) {
      const int64_t ny = y + dy, nz = z + dz;
      if (ny < 0 || nz < 0 || ny > 0x1FFFFF || nz > 0x1FFFFF) continue;
      const auto it = rows.find(uint64_t(ny) | (uint64_t(nz) << kRowShift));
      if (it == rows.end()) continue;
      uint32_t c = it->second.first;
      for (uint32_t i = range.first; i < range.second; ++i) {
        if (map.voxels[i].label == 0) continue;
        const int64_t x = x_of(i);
        while (c < it->second.second && x_of(c) < x - 1) ++c;
        for (uint32_t k = c; k < it->second.second && x_of(k) <= x + 1; ++k)
          if (map.voxels[k].label == map.voxels[i].label) sets.Join(i, k);
      }
    }
    for (uint32_t i = range.first + 1; i < range.second; ++i)
      if (map.voxels[i].label != 0 && map.voxels[i].label == map.voxels[i - 1].label &&
          x_of(i) == x_of(i - 1) + 1)
        sets.Join(i, i - 1);
  }
  // Roots are the smallest index of their component, so ids follow key order.
  std::vector<uint32_t> size(n, 0);
  for (size_t i = 0; i < n; ++i)
    if (map.voxels[i].label != 0) ++size[sets.Find(uint32_t(i))];
  std::vector<uint32_t> id(n, 0);
  uint32_t next = 1;
  for (size_t i = 0; i < n; ++i) {
    LabelVoxel& v = map.voxels[i];
    v.instance = 0;
    if (v.label == 0) continue;
    const uint32_t root = sets.Find(uint32_t(i));
    if (size[root] < std::max<uint32_t>(min_instance_voxels, 1)) continue;
    if (id[root] == 0) id[root] = next++;
    v.instance = id[root];
  }
  SummariseInstances(map);
}

void SummariseInstances(LabelMap& map) {
  map.instances.clear();
  for (const LabelVoxel& v : map.voxels) {
    if (v.instance == 0) continue;
    if (v.instance > map.instances.size()) {
      const size_t first = map.instances.size();
      map.instances.resize(v.instance);
      for (size_t k = first; k < map.instances.size(); ++k) {
        map.instances[k].id = uint32_t(k + 1);
        map.instances[k].bounds_m = {Eigen::Vector3d::Constant(INFINITY),
                                     Eigen::Vector3d::Constant(-INFINITY)};
      }
    }
    LabelInstance& inst = map.instances[v.instance - 1];
    inst.label = v.label;
    const Eigen::Vector3d c = map.Center(v);
    const Eigen::Vector3d half = Eigen::Vector3d::Constant(0.5 * map.voxel_m);
    inst.bounds_m.min_m = inst.bounds_m.min_m.cwiseMin(c - half);
    inst.bounds_m.max_m = inst.bounds_m.max_m.cwiseMax(c + half);
    inst.centroid_m += c * double(v.label_points);
    inst.points += v.label_points;
    inst.mean_confidence += v.confidence * float(v.label_points);
    ++inst.voxels;
  }
  for (LabelInstance& inst : map.instances) {
    inst.centroid_m /= double(std::max<uint64_t>(inst.points, 1));
    inst.mean_confidence /= float(std::max<uint64_t>(inst.points, 1));
  }
}

}  // namespace hazmap::fusion
