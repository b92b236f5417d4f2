#include "storage/label_grid.h"

#include <openvdb/openvdb.h>

#include <algorithm>

#include "processing/core/voxel_key.h"
#include "storage/vdb_files.h"

namespace hazmap::storage {
namespace {

openvdb::Coord CoordOf(uint64_t key) {
  int64_t x, y, z;
  UnpackVoxelKey(key, &x, &y, &z);
  return openvdb::Coord(int(x), int(y), int(z));
}

template <typename GridT>
typename GridT::Ptr MakeGrid(const char* name, typename GridT::ValueType background,
                             double voxel_m) {
  auto g = GridT::create(background);
  g->setTransform(CellTransform(voxel_m));
  g->setName(name);
  return g;
}

template <typename GridT>
typename GridT::Ptr Find(const openvdb::GridPtrVec& grids, const std::string& name) {
  for (const auto& g : grids)
    if (g->getName() == name) return openvdb::gridPtrCast<GridT>(g);
  return nullptr;
}

}  // namespace

Status WriteLabelGrids(const std::filesystem::path& path, const fusion::LabelMap& map) {
  openvdb::initialize();
  try {
    const double v = map.voxel_m;
    auto label = MakeGrid<openvdb::Int32Grid>("label", 0, v);
    auto label_points = MakeGrid<openvdb::Int32Grid>("label_points", 0, v);
    auto points = MakeGrid<openvdb::Int32Grid>("points", 0, v);
    auto instance = MakeGrid<openvdb::Int32Grid>("instance", 0, v);
    auto confidence = MakeGrid<openvdb::FloatGrid>("confidence", 0.f, v);
    auto colour = MakeGrid<openvdb::Vec3SGrid>("colour", openvdb::Vec3s(0.f), v);
    std::vector<openvdb::Int32Grid::Ptr> views;
    for (int k = 0; k < map.views_per_voxel; ++k)
      views.push_back(MakeGrid<openvdb::Int32Grid>(("view." + std::to_string(k)).c_str(), -1, v));
    auto la = label->getAccessor();
    auto lpa = label_points->getAccessor();
    auto pa = points->getAccessor();
    auto ia = instance->getAccessor();
    auto ca = confidence->getAccessor();
    auto rgba = colour->getAccessor();
    for (size_t i = 0; i < map.voxels.size(); ++i) {
      const fusion::LabelVoxel& vox = map.voxels[i];
      const openvdb::Coord c = CoordOf(vox.key);
      pa.setValue(c, int32_t(vox.points));
      rgba.setValue(c, openvdb::Vec3s(float(vox.rgb[0]) / 255.f, float(vox.rgb[1]) / 255.f,
                                      float(vox.rgb[2]) / 255.f));
      if (vox.label == 0) continue;
      la.setValue(c, vox.label);
      lpa.setValue(c, int32_t(vox.label_points));
      ca.setValue(c, vox.confidence);
      if (vox.instance) ia.setValue(c, int32_t(vox.instance));
    }
    for (int k = 0; k < map.views_per_voxel; ++k) {
      auto a = views[size_t(k)]->getAccessor();
      for (size_t i = 0; i < map.voxels.size(); ++i) {
        const int32_t img = map.views[i * size_t(map.views_per_voxel) + size_t(k)];
        if (img >= 0) a.setValue(CoordOf(map.voxels[i].key), img);
      }
    }
    openvdb::GridPtrVec grids{points, label, label_points, confidence, instance, colour};
    for (auto& g : views) grids.push_back(g);
    return WriteGridsAtomic(path, grids);
  } catch (const openvdb::Exception& e) {
    return Internal("writing " + path.string() + ": " + e.what());
  }
}

Result<fusion::LabelMap> ReadLabelGrids(const std::filesystem::path& path) {
  openvdb::initialize();
  fusion::LabelMap map;
  try {
    HAZMAP_ASSIGN_OR_RETURN(openvdb::GridPtrVecPtr loaded, ReadAllGrids(path));
    const openvdb::GridPtrVecPtr grids = loaded;
    auto points = Find<openvdb::Int32Grid>(*grids, "points");
    auto label = Find<openvdb::Int32Grid>(*grids, "label");
    auto label_points = Find<openvdb::Int32Grid>(*grids, "label_points");
    auto instance = Find<openvdb::Int32Grid>(*grids, "instance");
    auto confidence = Find<openvdb::FloatGrid>(*grids, "confidence");
    auto colour = Find<openvdb::Vec3SGrid>(*grids, "colour");
    if (!points || !label || !label_points || !instance || !confidence || !colour)
      return DataLoss(path.string() +
                      ": not a label grid file (needs points, label, label_points, instance, "
                      "confidence, colour)");
    std::vector<openvdb::Int32Grid::Ptr> views;
    while (auto g = Find<openvdb::Int32Grid>(*grids, "view." + std::to_string(views.size())))
      views.push_back(g);
    map.voxel_m = points->voxelSize()[0];
    map.views_per_voxel = int(views.size());
    map.voxels.reserve(points->activeVoxelCount());
    for (auto it = points->cbeginValueOn(); it; ++it) {
      const openvdb::Coord c = it.getCoord();
      fusion::LabelVoxel v;
      v.key = PackVoxelKey(c.x(), c.y(), c.z());
      v.points = uint32_t(*it);
      map.voxels.push_back(v);
    }
    std::sort(
        map.voxels.begin(), map.voxels.end(),
        [](const fusion::LabelVoxel& a, const fusion::LabelVoxel& b) { return a.key < b.key; });
    auto la = label->getConstAccessor();
    auto lpa = label_points->getConstAccessor();
    auto ia = instance->getConstAccessor();
    auto ca = confidence->getConstAccessor();
    auto rgba = colour->getConstAccessor();
    std::vector<openvdb::Int32Grid::ConstAccessor> va;
    for (auto& g : views) va.push_back(g->getConstAccessor());
    map.views.resize(map.voxels.size() * views.size());
    for (size_t i = 0; i < map.voxels.size(); ++i) {
      fusion::LabelVoxel& v = map.voxels[i];
      const openvdb::Coord c = CoordOf(v.key);
      v.label = uint16_t(la.getValue(c));
      v.label_points = uint32_t(lpa.getValue(c));
      v.instance = uint32_t(ia.getValue(c));
      v.confidence = ca.getValue(c);
      const openvdb::Vec3s rgb = rgba.getValue(c);
      for (int k = 0; k < 3; ++k)
        v.rgb[size_t(k)] = uint8_t(std::clamp(std::lround(rgb[k] * 255.f), 0L, 255L));
      for (size_t k = 0; k < va.size(); ++k) map.views[i * va.size() + k] = va[k].getValue(c);
    }
  } catch (const openvdb::Exception& e) {
    return DataLoss("reading " + path.string() + ": " + e.what());
  }
  fusion::SummariseInstances(map);
  return map;
}

}  // namespace hazmap::storage
