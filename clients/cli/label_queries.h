// `hazmap query labels|classes|evidence`: the fused label layer over gRPC.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <optional>

#include "clients/lib/client.h"

namespace hazmap::cli {

struct LabelCommands;

// Registers the subcommands on `query`.
std::shared_ptr<LabelCommands> AddLabelCommands(CLI::App& query);
// Runs the parsed label command; nullopt when none was given.
std::optional<int> RunLabelCommand(const LabelCommands& commands, client::Client& client);

}  // namespace hazmap::cli
