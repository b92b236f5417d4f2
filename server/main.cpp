// hazmapd: the hazmap gRPC server.
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>

#include <tbb/global_control.h>

#include <CLI/CLI.hpp>
#include <csignal>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>

#include "ingest/sha256.h"
#include "server/auth.h"
#include "server/config.h"
#include "server/core.h"
#include "server/log.h"
#include "server/services.h"
#include "server/work_pool.h"
#include "storage/files.h"

namespace {

using namespace hazmap;
using namespace hazmap::server;

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

int Fail(const Status& s) {
  std::cerr << "hazmapd: " << s.message() << "\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  ServerConfig cfg;
  // Pass 1: the config file, so that flags given in pass 2 override it.
  {
    CLI::App pre;
    pre.allow_extras();
    pre.set_help_flag();
    std::string config_path;
    pre.add_option("--config", config_path);
    try {
      pre.parse(argc, argv);
    } catch (const CLI::ParseError&) {
    }
    if (!config_path.empty()) {
      if (Status s = ApplyConfigFile(config_path, cfg); !s.ok()) return Fail(s);
    }
  }
  CLI::App app{"hazmapd - the hazmap spatial hazard database server"};
  std::string config_path, data_dir = cfg.core.data_dir.string();
  bool hash_token = false;
  app.add_option("--config", config_path, "JSON config file (flags override its keys)");
  app.add_option("--data-dir", data_dir, "data directory (catalog.sqlite, sessions/, uploads/)");
  app.add_option("--listen", cfg.listen, "HOST:PORT to serve on; port 0 picks a free port")
      ->capture_default_str();
  app.add_option("--tokens-file", cfg.tokens_file, "lines 'ROLE SHA256(token) [NAME]'");
  app.add_flag("--insecure-no-auth", cfg.insecure_no_auth,
               "no authentication (only on a loopback address)");
  app.add_option("--tls-cert", cfg.tls_cert, "PEM certificate chain");
  app.add_option("--tls-key", cfg.tls_key, "PEM private key");
  app.add_option("--port-file", cfg.port_file, "write the bound port here once serving");
  app.add_option("--log-format", cfg.log_format, "text | json")->capture_default_str();
  app.add_option("--workers", cfg.core.workers, "processing job threads")->capture_default_str();
  app.add_option("--processing-threads", cfg.processing_threads,
                 "threads the processing stages use (0 = all cores)")
      ->capture_default_str();
  app.add_option("--rpc-threads", cfg.rpc_threads, "threads for blocking RPC work")
      ->capture_default_str();
  app.add_option("--queue-capacity", cfg.core.queue_capacity, "jobs waiting at most")
      ->capture_default_str();
  app.add_option("--max-message-bytes", cfg.max_message_bytes, "gRPC message size limit")
      ->capture_default_str();
  app.add_option("--max-upload-bytes", cfg.core.max_upload_bytes, "bytes per session upload")
      ->capture_default_str();
  app.add_option("--max-result-points", cfg.core.max_result_points,
                 "PointsInRegion limit (RESOURCE_EXHAUSTED past it)")
      ->capture_default_str();
  app.add_option("--map-cache", cfg.core.map_cache_size, "session maps kept open")
      ->capture_default_str();
  app.add_option("--voxel-size-m", cfg.core.process.accumulate.voxel_size_m,
                 "de-duplication voxel of the accumulated map, m")
      ->capture_default_str();
  app.add_flag("--hash-token", hash_token,
               "read a token on stdin, print its sha256 for the tokens file, exit");
  CLI11_PARSE(app, argc, argv);

  if (hash_token) {
    std::string token;
    std::getline(std::cin, token);
    std::cout << ingest::Sha256Hex(token) << "\n";
    return 0;
  }
  cfg.core.data_dir = data_dir;
  if (Status s = ValidateConfig(cfg); !s.ok()) return Fail(s);
  SetLogFormat(cfg.log_format == "json" ? LogFormat::kJson : LogFormat::kText);

  Result<TokenStore> tokens = cfg.insecure_no_auth ? Result<TokenStore>(TokenStore::AllowAll())
                                                   : TokenStore::Load(cfg.tokens_file);
  if (!tokens.ok()) return Fail(tokens.status());

  // SIGTERM/SIGINT are taken by sigwait below, in no other thread.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  // The processing stages parallelise with TBB; this caps them process-wide.
  std::optional<tbb::global_control> processing_threads;
  if (cfg.processing_threads > 0)
    processing_threads.emplace(tbb::global_control::max_allowed_parallelism,
                               size_t(cfg.processing_threads));
  Result<std::unique_ptr<Core>> core = Core::Open(cfg.core);
  if (!core.ok()) return Fail(core.status());
  Log(LogLevel::kInfo, "catalog.opened", {{"data_dir", cfg.core.data_dir.string()}});

  WorkPool pool(cfg.rpc_threads);
  auto services = MakeServices(**core, *tokens, pool, ServiceOptions{});
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  std::shared_ptr<grpc::ServerCredentials> creds;
  if (!cfg.tls_cert.empty()) {
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({ReadFile(cfg.tls_key), ReadFile(cfg.tls_cert)});
    creds = grpc::SslServerCredentials(ssl);
  } else {
    creds = grpc::InsecureServerCredentials();
  }
  int port = 0;
  builder.AddListeningPort(cfg.listen, creds, &port);
  builder.SetMaxReceiveMessageSize(static_cast<int>(cfg.max_message_bytes));
  builder.SetMaxSendMessageSize(static_cast<int>(cfg.max_message_bytes));
  for (auto& s : services) builder.RegisterService(s.get());
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || port == 0) {
    return Fail(Status(StatusCode::kUnavailable, "cannot listen on " + cfg.listen));
  }
  if (!cfg.port_file.empty()) {
    if (Status s = storage::WriteFileAtomic(cfg.port_file, std::to_string(port) + "\n"); !s.ok()) {
      return Fail(s);
    }
  }
  Log(LogLevel::kInfo, "serving",
      {{"listen", cfg.listen},
       {"port", std::to_string(port)},
       {"tls", cfg.tls_cert.empty() ? "off" : "on"},
       {"auth", cfg.insecure_no_auth ? "none" : "tokens"}});

  int sig = 0;
  sigwait(&signals, &sig);
  Log(LogLevel::kInfo, "shutdown", {{"signal", sig == SIGTERM ? "SIGTERM" : "SIGINT"}});
  server->Shutdown(std::chrono::system_clock::now() +
                   std::chrono::milliseconds(static_cast<int64_t>(cfg.shutdown_grace_s * 1000)));
  (*core)->Shutdown();
  Log(LogLevel::kInfo, "stopped");
  return 0;
}
