// hazmapd's configuration: defaults here, then the optional --config JSON file,
// then command-line flags (which win).
#pragma once

#include <cstdint>
#include <string>

#include "processing/core/status.h"
#include "server/core_options.h"

namespace hazmap::server {

struct ServerConfig {
  std::string listen = "127.0.0.1:50051";  // HOST:PORT; port 0 picks a free one
  std::string tokens_file;                 // required unless insecure_no_auth
  bool insecure_no_auth = false;           // loopback development only
  std::string tls_cert;                    // PEM; with tls_key enables TLS
  std::string tls_key;
  std::string port_file;                   // written with the bound port once serving
  std::string log_format = "text";         // text | json
  int rpc_threads = 4;                     // pool for work outside gRPC reactions
  int processing_threads = 0;              // TBB threads inside a job; 0 = all cores
  uint64_t max_message_bytes = 16u << 20;  // per gRPC message, both directions
  double shutdown_grace_s = 10;            // in-flight calls get this long on SIGTERM
  CoreOptions core;
};

// Applies the keys of a JSON config file; unknown keys are an error.
Status ApplyConfigFile(const std::string& path, ServerConfig& config);
// Checks combinations (auth, TLS, loopback) before the server starts.
Status ValidateConfig(const ServerConfig& config);
bool IsLoopbackListen(const std::string& listen);

}  // namespace hazmap::server
