// `hazmap health|upload|jobs|sessions`: the server's sessions and their jobs.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <optional>
#include <string>

#include "clients/lib/client.h"

namespace hazmap::cli {

struct SessionCommands;

// Registers the commands on `app`.
std::shared_ptr<SessionCommands> AddSessionCommands(CLI::App& app);
// Runs the parsed command; nullopt when none of these was given. `server`
// names the server in what is printed.
std::optional<int> RunSessionCommand(const SessionCommands& commands, client::Client& client,
                                     const std::string& server);

}  // namespace hazmap::cli
