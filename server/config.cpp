#include "server/config.h"

#include <nlohmann/json.hpp>

#include <fstream>

namespace hazmap::server {

Status ApplyConfigFile(const std::string& path, ServerConfig& c) {
  std::ifstream in(path);
  if (!in) return NotFound("config file " + path + " cannot be opened");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {  // parse_error, or out_of_range for 1e999
    return InvalidArgument(path + ": " + e.what());
  }
  if (!j.is_object()) return InvalidArgument(path + ": must hold a JSON object");
  try {
    for (const auto& [key, v] : j.items()) {
      if (key == "data_dir")
        c.core.data_dir = v.get<std::string>();
      else if (key == "listen")
        c.listen = v.get<std::string>();
      else if (key == "tokens_file")
        c.tokens_file = v.get<std::string>();
      else if (key == "insecure_no_auth")
        c.insecure_no_auth = v.get<bool>();
      else if (key == "tls_cert")
        c.tls_cert = v.get<std::string>();
      else if (key == "tls_key")
        c.tls_key = v.get<std::string>();
      else if (key == "log_format")
        c.log_format = v.get<std::string>();
      else if (key == "rpc_threads")
        c.rpc_threads = v.get<int>();
      else if (key == "processing_threads")
        c.processing_threads = v.get<int>();
      else if (key == "max_message_bytes")
        c.max_message_bytes = v.get<uint64_t>();
      else if (key == "shutdown_grace_s")
        c.shutdown_grace_s = v.get<double>();
      else if (key == "workers")
        c.core.workers = v.get<int>();
      else if (key == "queue_capacity")
        c.core.queue_capacity = v.get<size_t>();
      else if (key == "max_upload_bytes")
        c.core.max_upload_bytes = v.get<uint64_t>();
      else if (key == "max_result_points")
        c.core.max_result_points = v.get<uint64_t>();
      else if (key == "map_cache_size")
        c.core.map_cache_size = v.get<size_t>();
      else if (key == "voxel_size_m")
        c.core.process.accumulate.voxel_size_m = v.get<double>();
      else if (key == "grid_voxel_size_m")
        c.core.process.grid.grid_voxel_size_m = v.get<double>();
      else
        return InvalidArgument(path + ": unknown key \"" + key + "\"");
    }
  } catch (const nlohmann::json::type_error& e) {
    return InvalidArgument(path + ": wrong type: " + e.what());
  }
  return Status::Ok();
}

bool IsLoopbackListen(const std::string& listen) {
  const size_t colon = listen.rfind(':');
  const std::string host = colon == std::string::npos ? listen : listen.substr(0, colon);
  return host == "localhost" || host == "[::1]" || host.rfind("127.", 0) == 0;
}

Status ValidateConfig(const ServerConfig& c) {
  if (c.core.data_dir.empty()) return InvalidArgument("--data-dir is required");
  if (c.insecure_no_auth && !IsLoopbackListen(c.listen)) {
    return InvalidArgument(
        "--insecure-no-auth is allowed only on a loopback address (127.x, "
        "localhost, [::1]), not on " +
        c.listen);
  }
  if (!c.insecure_no_auth && c.tokens_file.empty()) {
    return InvalidArgument("--tokens-file is required (or --insecure-no-auth on loopback)");
  }
  if (c.tls_cert.empty() != c.tls_key.empty()) {
    return InvalidArgument("--tls-cert and --tls-key go together");
  }
  if (c.log_format != "text" && c.log_format != "json") {
    return InvalidArgument("--log-format must be text or json");
  }
  if (c.core.workers < 1 || c.rpc_threads < 1) {
    return InvalidArgument("--workers and --rpc-threads must be >= 1");
  }
  if (c.max_message_bytes < (1u << 16)) {
    return InvalidArgument("--max-message-bytes must be at least 65536");
  }
  if (c.processing_threads < 0) {
    return InvalidArgument("--processing-threads must be >= 0 (0: all cores)");
  }
  if (c.core.queue_capacity < 1 || c.core.map_cache_size < 1 || c.core.max_upload_bytes < 1 ||
      c.core.max_result_points < 1) {
    return InvalidArgument(
        "--queue-capacity, --map-cache, --max-upload-bytes and --max-result-points must be >= 1");
  }
  if (!(c.shutdown_grace_s >= 0 && c.shutdown_grace_s <= 3600)) {
    return InvalidArgument("shutdown_grace_s must be in [0, 3600] seconds");
  }
  return Status::Ok();
}

}  // namespace hazmap::server
