// How the `hazmap` CLI reports: one JSON object per result with --json, text
// otherwise; errors name the problem and how to fix it.
#pragma once

#include <cstdint>
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>

#include "processing/core/status.h"

namespace hazmap::cli {

inline bool g_json = false;

// One line of JSON. Never throws: bytes that are not UTF-8 (a path the user
// typed, say) are written as U+FFFD.
inline std::string JsonLine(const nlohmann::json& j) {
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

inline int Fail(const Status& s) {
  if (g_json) {
    std::cout << JsonLine(
                     {{"error", {{"code", StatusCodeName(s.code())}, {"message", s.message()}}}})
              << "\n";
  } else {
    std::cerr << "hazmap: " << StatusCodeName(s.code()) << ": " << s.message() << "\n";
    if (s.code() == StatusCode::kUnavailable) {
      std::cerr << "  is hazmapd running? set --server or HAZMAP_SERVER (HOST:PORT)\n";
    } else if (s.code() == StatusCode::kUnauthenticated) {
      std::cerr << "  pass --token or set HAZMAP_TOKEN\n";
    }
  }
  return 1;
}

// One result: JSON with --json, a line of text otherwise.
inline void Say(const nlohmann::json& json, const std::string& text) {
  std::cout << (g_json ? JsonLine(json) : text) << "\n";
}

inline std::string Bytes(uint64_t n) {
  char buf[32];
  if (n >= (1u << 30))
    std::snprintf(buf, sizeof buf, "%.2f GiB", n / double(1u << 30));
  else if (n >= (1u << 20))
    std::snprintf(buf, sizeof buf, "%.1f MiB", n / double(1u << 20));
  else
    std::snprintf(buf, sizeof buf, "%.1f KiB", n / 1024.0);
  return buf;
}

}  // namespace hazmap::cli
