// An options struct's JSON keys and where each value lives: one table read
// and written the same way for the processing options (map.json, a job's
// options) and hazmapd's config file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

#include "processing/core/status.h"

namespace hazmap::pipeline {

class OptionKeys {
 public:
  using Target =
      std::variant<double*, bool*, int*, uint64_t*, std::string*, std::filesystem::path*>;

  // `what` names the options in errors ("processing options", the config file's path).
  explicit OptionKeys(std::string what) : what_(std::move(what)) {}
  OptionKeys& Add(const char* key, Target target) {
    keys_.emplace_back(key, target);
    return *this;
  }

  // Sets the values that the JSON object `text` gives; the others keep theirs.
  // INVALID_ARGUMENT names an unknown key, a value of the wrong type or out of
  // range, or text that is not a JSON object.
  Status Apply(std::string_view text) const;
  // Every key with its value, as a JSON object.
  std::string ToJson() const;

 private:
  std::string what_;
  std::vector<std::pair<const char*, Target>> keys_;
};

}  // namespace hazmap::pipeline
