#include "storage/gas_grid.h"

#include <openvdb/openvdb.h>

#include <algorithm>

#include "processing/core/voxel_key.h"
#include "storage/vdb_files.h"

namespace hazmap::storage {
namespace {

constexpr const char* kWalls = "walls";
constexpr const char* kBackground = "hazmap_background";
constexpr const char* kNoise = "hazmap_noise";

}  // namespace

Status WriteGasGrids(const std::filesystem::path& path, const std::vector<gas::GasMap>& maps,
                     const gas::WallGrid& walls) {
  openvdb::initialize();
  try {
    openvdb::GridPtrVec grids;
    for (const gas::GasMap& m : maps) {
      const auto add = [&](const char* suffix, const std::vector<float>& v, float background) {
        auto g = openvdb::FloatGrid::create(background);
        g->setTransform(CellTransform(m.cell_m));
        g->setName(m.species + "." + suffix);
        g->setGridClass(openvdb::GRID_FOG_VOLUME);
        auto acc = g->getAccessor();
        for (size_t i = 0; i < m.size(); ++i)
          acc.setValue(openvdb::Coord(m.cells[i].x(), m.cells[i].y(), m.cells[i].z()), v[i]);
        g->insertMeta(kBackground, openvdb::DoubleMetadata(m.background));
        g->insertMeta(kNoise, openvdb::DoubleMetadata(m.noise));
        grids.push_back(g);
      };
      add("mean", m.mean, float(m.background));
      add("variance", m.variance, 0.f);
      add("confidence", m.confidence, 0.f);
    }
    auto mask = openvdb::MaskGrid::create();
    mask->setTransform(CellTransform(walls.voxel_m()));
    mask->setName(kWalls);
    auto acc = mask->getAccessor();
    for (uint64_t key : walls.voxels()) {
      int64_t x, y, z;
      UnpackVoxelKey(key, &x, &y, &z);
      acc.setValueOn(openvdb::Coord(int(x), int(y), int(z)));
    }
    grids.push_back(mask);
    return WriteGridsAtomic(path, grids);
  } catch (const openvdb::Exception& e) {
    return Internal("writing " + path.string() + ": " + e.what());
  }
}

Result<GasGrids> ReadGasGrids(const std::filesystem::path& path) {
  openvdb::initialize();
  GasGrids out;
  try {
    HAZMAP_ASSIGN_OR_RETURN(openvdb::GridPtrVecPtr loaded, ReadAllGrids(path));
    const openvdb::GridPtrVecPtr grids = loaded;
    auto find = [&](const std::string& name) -> openvdb::FloatGrid::Ptr {
      for (const auto& g : *grids)
        if (g->getName() == name) return openvdb::gridPtrCast<openvdb::FloatGrid>(g);
      return nullptr;
    };
    for (const auto& base : *grids) {
      const std::string name = base->getName();
      if (name == kWalls) {
        auto mask = openvdb::gridPtrCast<openvdb::MaskGrid>(base);
        if (!mask) return DataLoss(path.string() + ": grid 'walls' is not a MaskGrid");
        out.walls = gas::WallGrid(mask->voxelSize()[0]);
        for (auto it = mask->cbeginValueOn(); it; ++it) {
          const openvdb::Coord c = it.getCoord();
          out.walls.InsertVoxel(PackVoxelKey(c.x(), c.y(), c.z()));
        }
        continue;
      }
      const std::string suffix = ".mean";
      if (name.size() <= suffix.size() ||
          name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0)
        continue;
      const std::string species = name.substr(0, name.size() - suffix.size());
      auto mean = openvdb::gridPtrCast<openvdb::FloatGrid>(base);
      auto variance = find(species + ".variance"), confidence = find(species + ".confidence");
      if (!mean || !variance || !confidence)
        return DataLoss(path.string() + ": species '" + species +
                        "' lacks a float mean, variance or confidence grid");
      gas::GasMap m;
      m.species = species;
      m.cell_m = mean->voxelSize()[0];
      if (auto b = mean->getMetadata<openvdb::DoubleMetadata>(kBackground))
        m.background = b->value();
      if (auto n = mean->getMetadata<openvdb::DoubleMetadata>(kNoise)) m.noise = n->value();
      for (auto it = mean->cbeginValueOn(); it; ++it) {
        const openvdb::Coord c = it.getCoord();
        m.cells.emplace_back(c.x(), c.y(), c.z());
      }
      std::sort(m.cells.begin(), m.cells.end(),
                [](const Eigen::Vector3i& a, const Eigen::Vector3i& b) {
                  return PackVoxelKey(a.x(), a.y(), a.z()) < PackVoxelKey(b.x(), b.y(), b.z());
                });
      auto ma = mean->getConstAccessor();
      auto va = variance->getConstAccessor();
      auto ca = confidence->getConstAccessor();
      for (const Eigen::Vector3i& c : m.cells) {
        const openvdb::Coord k(c.x(), c.y(), c.z());
        m.mean.push_back(ma.getValue(k));
        m.variance.push_back(va.getValue(k));
        m.confidence.push_back(ca.getValue(k));
      }
      out.maps.push_back(std::move(m));
    }
  } catch (const openvdb::Exception& e) {
    return DataLoss("reading " + path.string() + ": " + e.what());
  }
  std::sort(out.maps.begin(), out.maps.end(),
            [](const gas::GasMap& a, const gas::GasMap& b) { return a.species < b.species; });
  return out;
}

}  // namespace hazmap::storage
