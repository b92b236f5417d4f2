// `hazmap export MAPDIR --out F.ply`: a map's points as a coloured PLY that
// CloudCompare and MeshLab open, coloured by fused colour, class or label
// confidence; the label and its confidence ride along as scalar fields.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <optional>

namespace hazmap::cli {

struct ExportCommand;

std::shared_ptr<ExportCommand> AddExportCommand(CLI::App& app);
// Runs the parsed export; nullopt when it was not given.
std::optional<int> RunExportCommand(const ExportCommand& command);

}  // namespace hazmap::cli
