#include "server/log.h"

#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include <atomic>

#include "storage/catalog.h"

namespace hazmap::server {
namespace {

std::atomic<LogFormat> g_format{LogFormat::kText};

spdlog::logger& Logger() {
  static auto logger = [] {
    auto l = spdlog::stderr_logger_mt("hazmapd");
    l->set_pattern("%Y-%m-%dT%H:%M:%S.%eZ %l %v", spdlog::pattern_time_type::utc);
    l->set_level(spdlog::level::debug);
    return l;
  }();
  return *logger;
}

// A log line must never throw: bytes that are not UTF-8 (a file name from an
// upload, say) become U+FFFD instead of ending the server.
std::string Dump(const nlohmann::json& j) {
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::string Quote(const std::string& v) {
  if (!v.empty() && v.find_first_of(" \t\"=") == std::string::npos) return v;
  return Dump(nlohmann::json(v));
}

}  // namespace

void SetLogFormat(LogFormat format) {
  g_format = format;
  if (format == LogFormat::kJson) Logger().set_pattern("%v");
}

void Log(LogLevel level, std::string_view event,
         std::initializer_list<std::pair<std::string_view, std::string>> fields) {
  const auto spd = level == LogLevel::kDebug  ? spdlog::level::debug
                   : level == LogLevel::kInfo ? spdlog::level::info
                   : level == LogLevel::kWarn ? spdlog::level::warn
                                              : spdlog::level::err;
  std::string line;
  if (g_format == LogFormat::kJson) {
    nlohmann::json j = {{"ts", storage::NowIso8601()},
                        {"level", spdlog::level::to_string_view(spd).data()},
                        {"event", std::string(event)}};
    for (const auto& [k, v] : fields) j[std::string(k)] = v;
    line = Dump(j);
  } else {
    line = "event=" + std::string(event);
    for (const auto& [k, v] : fields) line += " " + std::string(k) + "=" + Quote(v);
  }
  Logger().log(spd, line);
  Logger().flush();
}

}  // namespace hazmap::server
