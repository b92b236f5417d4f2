// The CLI's offline commands: simulate, import, sample, validate (and, with
// the evaluation and pipeline libraries, eval and process). They call the
// libraries directly; no server is involved except for `eval --server`.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <optional>

#include "clients/lib/client.h"

namespace hazmap::cli {

struct OfflineCommands;

// Registers the offline subcommands and their options on `app`. `connection`
// (the global --server/--token/--tls-ca) serves `eval --session`.
std::shared_ptr<OfflineCommands> AddOfflineCommands(CLI::App& app,
                                                    const client::ClientOptions* connection);
// Runs the parsed offline command; nullopt when none was given.
std::optional<int> RunOfflineCommand(const OfflineCommands& commands);

}  // namespace hazmap::cli
