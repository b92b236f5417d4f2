// `hazmap plan compartments|skeleton|path|check`: PlanningService over gRPC.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <optional>

#include "clients/lib/client.h"

namespace hazmap::cli {

struct PlanCommands;

// Registers `plan` and its subcommands on the app.
std::shared_ptr<PlanCommands> AddPlanCommands(CLI::App& app);
// Runs the parsed plan command; nullopt when none was given.
std::optional<int> RunPlanCommand(const PlanCommands& commands, client::Client& client);

}  // namespace hazmap::cli
