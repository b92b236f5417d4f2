// The only translation unit of storage/ that includes OpenVDB's point headers.
#include "storage/point_grid.h"

#include <openvdb/openvdb.h>
#include <openvdb/points/PointAttribute.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointCount.h>
#include <openvdb/tools/PointIndexGrid.h>

#include <algorithm>
#include <mutex>

#include "storage/files.h"

namespace hazmap::storage {
namespace {

namespace vp = openvdb::points;

constexpr const char* kGridName = "points";
constexpr const char* kIntensity = "intensity";
constexpr const char* kNormal = "normal";
constexpr const char* kRgb = "rgb";  // int32 0xRRGGBB
constexpr const char* kLabel = "label";
constexpr const char* kLabelConfidence = "label_confidence";
constexpr const char* kSourceVoxelMeta = "hazmap_source_voxel_size_m";

void InitOpenVdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

// Adapts std::vector<Eigen::Vector3f> to OpenVDB's PointAttributeVector interface.
class PositionWrapper {
 public:
  using PosType = openvdb::Vec3R;
  using value_type = openvdb::Vec3R;
  explicit PositionWrapper(const std::vector<Eigen::Vector3f>& p) : p_(p) {}
  size_t size() const { return p_.size(); }
  void getPos(size_t n, openvdb::Vec3R& xyz) const {
    xyz = openvdb::Vec3R(p_[n].x(), p_[n].y(), p_[n].z());
  }

 private:
  const std::vector<Eigen::Vector3f>& p_;
};

}  // namespace

Status PointGridOptions::Validate() const {
  if (!(grid_voxel_size_m > 0)) return InvalidArgument("grid_voxel_size_m must be > 0");
  return Status::Ok();
}

Status WritePointGrid(const std::filesystem::path& path, const PointCloud& cloud,
                      const PointGridOptions& options) {
  if (!(options.grid_voxel_size_m > 0)) {
    return InvalidArgument("grid_voxel_size_m must be > 0");
  }
  if (cloud.has_intensity() && cloud.intensity.size() != cloud.size()) {
    return InvalidArgument("intensity array length differs from the point count");
  }
  if (cloud.has_normal() && cloud.normal.size() != cloud.size()) {
    return InvalidArgument("normal array length differs from the point count");
  }
  if ((cloud.has_rgb() && cloud.rgb.size() != cloud.size()) ||
      (cloud.has_label() &&
       (cloud.label.size() != cloud.size() || cloud.label_confidence.size() != cloud.size()))) {
    return InvalidArgument(
        "rgb, label or label_confidence array length differs from the point count");
  }
  InitOpenVdb();
  try {
    auto transform = openvdb::math::Transform::createLinearTransform(options.grid_voxel_size_m);
    PositionWrapper positions(cloud.xyz_m);
    auto index_grid =
        openvdb::tools::createPointIndexGrid<openvdb::tools::PointIndexGrid>(positions, *transform);
    auto grid = vp::createPointDataGrid<vp::NullCodec, vp::PointDataGrid>(*index_grid, positions,
                                                                          *transform);
    if (cloud.has_intensity()) {
      vp::appendAttribute<float>(grid->tree(), kIntensity);
      vp::PointAttributeVector<float> values(cloud.intensity);
      vp::populateAttribute(grid->tree(), index_grid->tree(), kIntensity, values);
    }
    if (cloud.has_normal()) {
      // Unit vectors in 16 bits (OpenVDB UnitVecCodec): within 1.7 deg, enough for
      // view-angle weights.
      vp::appendAttribute<openvdb::Vec3f, vp::UnitVecCodec>(grid->tree(), kNormal);
      std::vector<openvdb::Vec3f> normals(cloud.size());
      for (size_t i = 0; i < cloud.size(); ++i)
        normals[i] = openvdb::Vec3f(cloud.normal[i].x(), cloud.normal[i].y(), cloud.normal[i].z());
      vp::PointAttributeVector<openvdb::Vec3f> values(normals);
      vp::populateAttribute(grid->tree(), index_grid->tree(), kNormal, values);
    }
    if (cloud.has_rgb()) {
      vp::appendAttribute<int32_t>(grid->tree(), kRgb);
      std::vector<int32_t> packed(cloud.size());
      for (size_t i = 0; i < cloud.size(); ++i)
        packed[i] =
            int32_t(cloud.rgb[i][0]) << 16 | int32_t(cloud.rgb[i][1]) << 8 | cloud.rgb[i][2];
      vp::PointAttributeVector<int32_t> values(packed);
      vp::populateAttribute(grid->tree(), index_grid->tree(), kRgb, values);
    }
    if (cloud.has_label()) {
      vp::appendAttribute<int32_t>(grid->tree(), kLabel);
      const std::vector<int32_t> labels(cloud.label.begin(), cloud.label.end());
      vp::PointAttributeVector<int32_t> values(labels);
      vp::populateAttribute(grid->tree(), index_grid->tree(), kLabel, values);
      vp::appendAttribute<float>(grid->tree(), kLabelConfidence);
      vp::PointAttributeVector<float> conf(cloud.label_confidence);
      vp::populateAttribute(grid->tree(), index_grid->tree(), kLabelConfidence, conf);
    }
    grid->setName(kGridName);
    grid->insertMeta(kSourceVoxelMeta, openvdb::DoubleMetadata(options.source_voxel_size_m));
    return WriteFileAtomicWith(path, [&](const std::filesystem::path& tmp) -> Status {
      openvdb::io::File file(tmp.string());
      file.write({grid});
      file.close();
      return Status::Ok();
    });
  } catch (const openvdb::Exception& e) {
    return Internal("writing " + path.string() + ": " + e.what());
  }
}

struct PointGrid::Impl {
  vp::PointDataGrid::Ptr grid;
  std::vector<std::string> attributes;
  uint64_t count = 0;
  double source_voxel_size_m = 0;

  // Calls fn(leaf, fully_inside) for leaves whose world box meets the region's bounds.
  template <typename Fn>
  void ForLeaves(const Region& region, Fn&& fn) const {
    const AxisAlignedBox rb = region.Bounds();
    const openvdb::math::Transform& xf = grid->transform();
    for (auto leaf = grid->tree().cbeginLeaf(); leaf; ++leaf) {
      const openvdb::CoordBBox ib = leaf->getNodeBoundingBox();
      const openvdb::Vec3d lo = xf.indexToWorld(ib.min().asVec3d() - openvdb::Vec3d(0.5));
      const openvdb::Vec3d hi = xf.indexToWorld(ib.max().asVec3d() + openvdb::Vec3d(0.5));
      bool overlaps = true;
      for (int a = 0; a < 3; ++a)
        overlaps = overlaps && lo[a] <= rb.max_m[a] && hi[a] >= rb.min_m[a];
      if (!overlaps) continue;
      bool inside = true;
      for (int cx = 0; cx < 2 && inside; ++cx)
        for (int cy = 0; cy < 2 && inside; ++cy)
          for (int cz = 0; cz < 2 && inside; ++cz)
            inside = region.Contains({cx ? hi[0] : lo[0], cy ? hi[1] : lo[1], cz ? hi[2] : lo[2]});
      fn(*leaf, inside);
    }
  }
};

PointGrid::PointGrid(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
PointGrid::~PointGrid() = default;

Result<std::shared_ptr<const PointGrid>> PointGrid::Open(const std::filesystem::path& path) {
  InitOpenVdb();
  auto impl = std::make_unique<Impl>();
  try {
    openvdb::io::File file(path.string());
    file.open(/*delayLoad=*/false);
    openvdb::GridBase::Ptr base = file.readGrid(kGridName);
    file.close();
    impl->grid = openvdb::gridPtrCast<vp::PointDataGrid>(base);
    if (!impl->grid) return DataLoss(path.string() + ": grid 'points' is not a PointDataGrid");
  } catch (const openvdb::Exception& e) {
    return DataLoss("reading " + path.string() + ": " + e.what());
  }
  Impl& s = *impl;
  s.count = vp::pointCount(s.grid->tree());
  if (auto meta = s.grid->getMetadata<openvdb::DoubleMetadata>(kSourceVoxelMeta)) {
    s.source_voxel_size_m = meta->value();
  }
  if (auto leaf = s.grid->tree().cbeginLeaf()) {
    const auto& descriptor = leaf->attributeSet().descriptor();
    for (const auto& [name, index] : descriptor.map()) {
      if (name != "P") s.attributes.push_back(name);
    }
    std::sort(s.attributes.begin(), s.attributes.end());
  }
  return std::shared_ptr<const PointGrid>(new PointGrid(std::move(impl)));
}

uint64_t PointGrid::point_count() const { return impl_->count; }
std::vector<std::string> PointGrid::attributes() const { return impl_->attributes; }
double PointGrid::source_voxel_size_m() const { return impl_->source_voxel_size_m; }

uint64_t PointGrid::CountInRegion(const Region& region) const {
  uint64_t n = 0;
  const openvdb::math::Transform& xf = impl_->grid->transform();
  impl_->ForLeaves(region, [&](const vp::PointDataTree::LeafNodeType& leaf, bool inside) {
    if (inside) {
      n += leaf.pointCount();
      return;
    }
    vp::AttributeHandle<openvdb::Vec3f> pos(leaf.constAttributeArray("P"));
    for (auto idx = leaf.beginIndexOn(); idx; ++idx) {
      const openvdb::Vec3d w = xf.indexToWorld(pos.get(*idx) + idx.getCoord().asVec3d());
      if (region.Contains({w[0], w[1], w[2]})) ++n;
    }
  });
  return n;
}

void PointGrid::VisitRegion(const Region& region, size_t chunk_points, uint64_t limit,
                            const std::function<bool(const PointCloud& chunk)>& visit) const {
  chunk_points = std::max<size_t>(chunk_points, 1);
  auto has = [&](const char* name) {
    return std::find(impl_->attributes.begin(), impl_->attributes.end(), name) !=
           impl_->attributes.end();
  };
  const bool with_intensity = has(kIntensity), with_normal = has(kNormal), with_rgb = has(kRgb),
             with_label = has(kLabel) && has(kLabelConfidence);
  const openvdb::math::Transform& xf = impl_->grid->transform();
  PointCloud chunk;
  uint64_t sent = 0;
  bool stop = false;
  auto flush = [&] {
    if (chunk.size() == 0 || stop) return;
    sent += chunk.size();
    if (!visit(chunk) || sent >= limit) stop = true;
    chunk.xyz_m.clear();
    chunk.intensity.clear();
    chunk.normal.clear();
    chunk.rgb.clear();
    chunk.label.clear();
    chunk.label_confidence.clear();
  };
  impl_->ForLeaves(region, [&](const vp::PointDataTree::LeafNodeType& leaf, bool inside) {
    if (stop) return;
    vp::AttributeHandle<openvdb::Vec3f> pos(leaf.constAttributeArray("P"));
    std::unique_ptr<vp::AttributeHandle<float>> inten;
    if (with_intensity) {
      inten = std::make_unique<vp::AttributeHandle<float>>(leaf.constAttributeArray(kIntensity));
    }
    std::unique_ptr<vp::AttributeHandle<openvdb::Vec3f>> normal;
    if (with_normal) {
      normal =
          std::make_unique<vp::AttributeHandle<openvdb::Vec3f>>(leaf.constAttributeArray(kNormal));
    }
    std::unique_ptr<vp::AttributeHandle<int32_t>> rgb, label;
    std::unique_ptr<vp::AttributeHandle<float>> label_conf;
    if (with_rgb)
      rgb = std::make_unique<vp::AttributeHandle<int32_t>>(leaf.constAttributeArray(kRgb));
    if (with_label) {
      label = std::make_unique<vp::AttributeHandle<int32_t>>(leaf.constAttributeArray(kLabel));
      label_conf =
          std::make_unique<vp::AttributeHandle<float>>(leaf.constAttributeArray(kLabelConfidence));
    }
    for (auto idx = leaf.beginIndexOn(); idx && !stop; ++idx) {
      const openvdb::Vec3d w = xf.indexToWorld(pos.get(*idx) + idx.getCoord().asVec3d());
      if (!inside && !region.Contains({w[0], w[1], w[2]})) continue;
      chunk.xyz_m.emplace_back(static_cast<float>(w[0]), static_cast<float>(w[1]),
                               static_cast<float>(w[2]));
      if (inten) chunk.intensity.push_back(inten->get(*idx));
      if (normal) {
        const openvdb::Vec3f n = normal->get(*idx);
        chunk.normal.emplace_back(n[0], n[1], n[2]);
      }
      if (rgb) {
        const int32_t c = rgb->get(*idx);
        chunk.rgb.push_back({uint8_t(c >> 16), uint8_t(c >> 8), uint8_t(c)});
      }
      if (label) {
        chunk.label.push_back(uint16_t(label->get(*idx)));
        chunk.label_confidence.push_back(label_conf->get(*idx));
      }
      if (sent + chunk.size() >= limit || chunk.size() >= chunk_points) flush();
    }
  });
  flush();
}

PointCloud PointGrid::ReadAll() const {
  PointCloud all;
  all.xyz_m.reserve(point_count());
  const Region everything =
      *Region::FromAxisAligned({Eigen::Vector3d::Constant(-1e7), Eigen::Vector3d::Constant(1e7)});
  VisitRegion(everything, 1 << 16, UINT64_MAX, [&](const PointCloud& c) {
    all.xyz_m.insert(all.xyz_m.end(), c.xyz_m.begin(), c.xyz_m.end());
    all.intensity.insert(all.intensity.end(), c.intensity.begin(), c.intensity.end());
    all.normal.insert(all.normal.end(), c.normal.begin(), c.normal.end());
    all.rgb.insert(all.rgb.end(), c.rgb.begin(), c.rgb.end());
    all.label.insert(all.label.end(), c.label.begin(), c.label.end());
    all.label_confidence.insert(all.label_confidence.end(), c.label_confidence.begin(),
                                c.label_confidence.end());
    return true;
  });
  return all;
}

}  // namespace hazmap::storage
