#include "pipeline/option_keys.h"

#include <nlohmann/json.hpp>

#include <limits>

namespace hazmap::pipeline {
namespace {

using nlohmann::json;

// Sets *target from `value`, or says what it must be.
struct Setter {
  const json& value;
  std::string operator()(double* t) const {
    if (!value.is_number()) return "must be a number";
    *t = value.get<double>();
    return {};
  }
  std::string operator()(bool* t) const {
    if (!value.is_boolean()) return "must be true or false";
    *t = value.get<bool>();
    return {};
  }
  std::string operator()(int* t) const {
    if (!value.is_number_integer()) return "must be an integer";
    const bool fits = value.is_number_unsigned()
                          ? value.get<uint64_t>() <= uint64_t(std::numeric_limits<int>::max())
                          : value.get<int64_t>() >= std::numeric_limits<int>::min() &&
                                value.get<int64_t>() <= std::numeric_limits<int>::max();
    if (!fits) return "is out of range";
    *t = value.get<int>();
    return {};
  }
  std::string operator()(uint64_t* t) const {
    if (!value.is_number_integer() || (!value.is_number_unsigned() && value.get<int64_t>() < 0))
      return "must be an integer >= 0";
    *t = value.get<uint64_t>();
    return {};
  }
  std::string operator()(std::string* t) const {
    if (!value.is_string()) return "must be a string";
    *t = value.get<std::string>();
    return {};
  }
  std::string operator()(std::filesystem::path* t) const {
    if (!value.is_string()) return "must be a string (a path)";
    *t = value.get<std::string>();
    return {};
  }
};

}  // namespace

Status OptionKeys::Apply(std::string_view text) const {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, or out_of_range for 1e999
    return InvalidArgument(what_ + ": " + e.what());
  }
  if (!j.is_object()) return InvalidArgument(what_ + " must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    bool known = false;
    for (const auto& [name, target] : keys_) {
      if (key != name) continue;
      known = true;
      const std::string wrong = std::visit(Setter{value}, target);
      if (!wrong.empty()) return InvalidArgument(what_ + ": '" + key + "' " + wrong);
    }
    if (!known) return InvalidArgument(what_ + ": unknown key '" + key + "'");
  }
  return Status::Ok();
}

std::string OptionKeys::ToJson() const {
  json j = json::object();
  for (const auto& [name, target] : keys_)
    std::visit(
        [&, key = name](auto* t) {
          if constexpr (std::is_same_v<decltype(t), std::filesystem::path*>)
            j[key] = t->string();
          else
            j[key] = *t;
        },
        target);
  return j.dump();
}

}  // namespace hazmap::pipeline
