// Structured log lines: one event name and key=value fields (logfmt), or one
// JSON object per line with --log-format json.
#pragma once

#include <initializer_list>
#include <string>
#include <string_view>
#include <utility>

namespace hazmap::server {

enum class LogLevel { kDebug, kInfo, kWarn, kError };
enum class LogFormat { kText, kJson };

void SetLogFormat(LogFormat format);
void Log(LogLevel level, std::string_view event,
         std::initializer_list<std::pair<std::string_view, std::string>> fields = {});

}  // namespace hazmap::server
