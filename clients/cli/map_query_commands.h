// `hazmap query points|visible|gas`: the map's points and gas layer over gRPC.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <optional>

#include "clients/lib/client.h"

namespace hazmap::cli {

struct MapQueryCommands;

// Registers the subcommands on `query`.
std::shared_ptr<MapQueryCommands> AddMapQueryCommands(CLI::App& query);
// Runs the parsed command; nullopt when none of these was given.
std::optional<int> RunMapQueryCommand(const MapQueryCommands& commands, client::Client& client);

}  // namespace hazmap::cli
