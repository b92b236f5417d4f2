// `hazmap ihm ship|register|name-compartment|import|unresolved|link|query|report|sample`:
// the IHM-linking client over HazardService (sample is offline).
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <optional>

#include "clients/lib/client.h"

namespace hazmap::cli {

struct IhmCommands;

// Registers `ihm` and its subcommands on the app.
std::shared_ptr<IhmCommands> AddIhmCommands(CLI::App& app);
// Runs `hazmap ihm sample` (no server); nullopt when it was not given.
std::optional<int> RunIhmOfflineCommand(const IhmCommands& commands);
// Runs the parsed ihm command; nullopt when none was given.
std::optional<int> RunIhmCommand(const IhmCommands& commands, client::Client& client);

}  // namespace hazmap::cli
