// Internal to hazmap_storage_vdb: what the OpenVDB grid files share. Include
// only from the storage .cpp files that already include OpenVDB.
#pragma once

#include <openvdb/openvdb.h>

#include <filesystem>

#include "processing/core/status.h"
#include "storage/files.h"

namespace hazmap::storage {

// Index k's voxel centre at (k + 0.5) · voxel, as the floor-keyed voxels
// (processing/core/voxel_key.h) have it.
inline openvdb::math::Transform::Ptr CellTransform(double voxel_m) {
  auto t = openvdb::math::Transform::createLinearTransform(voxel_m);
  t->postTranslate(openvdb::Vec3d(0.5 * voxel_m));
  return t;
}

// Writes `grids` to `path` atomically; OpenVDB errors become INTERNAL.
inline Status WriteGridsAtomic(const std::filesystem::path& path,
                               const openvdb::GridPtrVec& grids) {
  try {
    return WriteFileAtomicWith(path, [&](const std::filesystem::path& tmp) -> Status {
      openvdb::io::File file(tmp.string());
      file.write(grids);
      file.close();
      return Status::Ok();
    });
  } catch (const openvdb::Exception& e) {
    return Internal("writing " + path.string() + ": " + e.what());
  }
}

// Every grid of the file, loaded; OpenVDB errors become DATA_LOSS.
inline Result<openvdb::GridPtrVecPtr> ReadAllGrids(const std::filesystem::path& path) {
  try {
    openvdb::io::File file(path.string());
    file.open(/*delayLoad=*/false);
    openvdb::GridPtrVecPtr grids = file.getGrids();
    file.close();
    return grids;
  } catch (const openvdb::Exception& e) {
    return DataLoss("reading " + path.string() + ": " + e.what());
  }
}

}  // namespace hazmap::storage
