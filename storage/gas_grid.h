// Gas maps in an OpenVDB file: per species FloatGrids "<species>.mean",
// ".variance" and ".confidence" (cell-centred, with the background as metadata)
// and a MaskGrid "walls". OpenVDB headers stay inside gas_grid.cpp.
#pragma once

#include <filesystem>
#include <vector>

#include "processing/gas_map.h"
#include "processing/status.h"

namespace hazmap::storage {

Status WriteGasGrids(const std::filesystem::path& path, const std::vector<GasMap>& maps,
                     const WallGrid& walls);

struct GasGrids {
  std::vector<GasMap> maps;
  WallGrid walls;
};
Result<GasGrids> ReadGasGrids(const std::filesystem::path& path);

}  // namespace hazmap::storage
