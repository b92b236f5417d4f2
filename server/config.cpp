#include "server/config.h"

#include <fstream>
#include <iterator>

#include "pipeline/option_keys.h"

namespace hazmap::server {

Status ApplyConfigFile(const std::string& path, ServerConfig& c) {
  std::ifstream in(path);
  if (!in) return NotFound("config file " + path + " cannot be opened");
  const std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  pipeline::OptionKeys keys(path);
  keys.Add("data_dir", &c.core.data_dir)
      .Add("listen", &c.listen)
      .Add("tokens_file", &c.tokens_file)
      .Add("insecure_no_auth", &c.insecure_no_auth)
      .Add("tls_cert", &c.tls_cert)
      .Add("tls_key", &c.tls_key)
      .Add("log_format", &c.log_format)
      .Add("rpc_threads", &c.rpc_threads)
      .Add("processing_threads", &c.processing_threads)
      .Add("max_message_bytes", &c.max_message_bytes)
      .Add("shutdown_grace_s", &c.shutdown_grace_s)
      .Add("workers", &c.core.workers)
      .Add("queue_capacity", &c.core.queue_capacity)
      .Add("max_upload_bytes", &c.core.max_upload_bytes)
      .Add("max_result_points", &c.core.max_result_points)
      .Add("map_cache_size", &c.core.map_cache_size)
      .Add("voxel_size_m", &c.core.process.accumulate.voxel_size_m)
      .Add("grid_voxel_size_m", &c.core.process.grid.grid_voxel_size_m);
  return keys.Apply(text);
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
