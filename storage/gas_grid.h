// Gas maps in an OpenVDB file: per species FloatGrids "<species>.mean",
// ".variance" and ".confidence" (cell-centred, with the background as metadata)
// and a MaskGrid "walls". OpenVDB headers stay inside gas_grid.cpp.
#pragma once

#include <filesystem>
#include <vector>

#include "processing/core/status.h"
#include "processing/gas/gas_map.h"

namespace hazmap::storage {

Status WriteGasGrids(const std::filesystem::path& path, const std::vector<gas::GasMap>& maps,
                     const gas::WallGrid& walls);

struct GasGrids {
  std::vector<gas::GasMap> maps;
  gas::WallGrid walls;
};
Result<GasGrids> ReadGasGrids(const std::filesystem::path& path);

}  // namespace hazmap::storage
