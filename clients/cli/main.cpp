// hazmap: the command-line client. Server commands speak gRPC through the
// client library; offline commands (clients/cli/offline.cpp) call the libraries.
#include <CLI/CLI.hpp>
#include <cstdlib>
#include <optional>
#include <string>

#include "clients/cli/ihm_commands.h"
#include "clients/cli/label_queries.h"
#include "clients/cli/map_export.h"
#include "clients/cli/map_query_commands.h"
#include "clients/cli/offline.h"
#include "clients/cli/output.h"
#include "clients/cli/plan_commands.h"
#include "clients/cli/session_commands.h"
#include "clients/lib/client.h"

namespace {

using namespace hazmap;
using namespace hazmap::cli;

std::string Env(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v && *v ? v : fallback;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"hazmap - client of the hazmap spatial hazard database"};
  app.require_subcommand(1);
  app.fallthrough();  // global flags (--json, --server) may follow the subcommand
  client::ClientOptions copt;
  copt.server = Env("HAZMAP_SERVER", copt.server);
  copt.token = Env("HAZMAP_TOKEN", "");
  app.add_option("--server", copt.server, "HOST:PORT of hazmapd (env HAZMAP_SERVER)")
      ->capture_default_str();
  app.add_option("--token", copt.token, "bearer token (env HAZMAP_TOKEN)");
  app.add_option("--tls-ca", copt.tls_ca, "PEM CA certificate: use TLS");
  app.add_flag("--json", g_json, "machine-readable output");

  const std::shared_ptr<SessionCommands> session_commands = AddSessionCommands(app);
  auto* query = app.add_subcommand("query", "spatial queries");
  query->require_subcommand(1);
  query->fallthrough();
  const std::shared_ptr<MapQueryCommands> map_commands = AddMapQueryCommands(*query);
  const std::shared_ptr<LabelCommands> label_commands = AddLabelCommands(*query);
  const std::shared_ptr<OfflineCommands> offline = AddOfflineCommands(app, &copt);
  const std::shared_ptr<ExportCommand> export_command = AddExportCommand(app);
  const std::shared_ptr<PlanCommands> plan_commands = AddPlanCommands(app);
  const std::shared_ptr<IhmCommands> ihm_commands = AddIhmCommands(app);

  CLI11_PARSE(app, argc, argv);

  // Commands that need no server first.
  if (std::optional<int> rc = RunOfflineCommand(*offline)) return *rc;
  if (std::optional<int> rc = RunExportCommand(*export_command)) return *rc;
  if (std::optional<int> rc = RunIhmOfflineCommand(*ihm_commands)) return *rc;

  client::Client c(copt);
  if (std::optional<int> rc = RunSessionCommand(*session_commands, c, copt.server)) return *rc;
  if (std::optional<int> rc = RunMapQueryCommand(*map_commands, c)) return *rc;
  if (std::optional<int> rc = RunLabelCommand(*label_commands, c)) return *rc;
  if (std::optional<int> rc = RunPlanCommand(*plan_commands, c)) return *rc;
  if (std::optional<int> rc = RunIhmCommand(*ihm_commands, c)) return *rc;
  return 0;
}
