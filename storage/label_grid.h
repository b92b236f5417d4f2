// A LabelMap in an OpenVDB file (labels.vdb): Int32Grids "label",
// "label_points", "points" and "instance", a FloatGrid "confidence", a
// Vec3SGrid "colour" (RGB in [0, 1]) and Int32Grids "view.K" (evidence images,
// -1 = none), all on the same voxels. OpenVDB headers stay inside label_grid.cpp.
#pragma once

#include <filesystem>

#include "processing/core/status.h"
#include "processing/fusion/label_map.h"

namespace hazmap::storage {

Status WriteLabelGrids(const std::filesystem::path& path, const fusion::LabelMap& map);
// The voxels in key order with the instance table rebuilt from them.
Result<fusion::LabelMap> ReadLabelGrids(const std::filesystem::path& path);

}  // namespace hazmap::storage
