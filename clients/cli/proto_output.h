// Printing API messages: protobuf as JSON (--json) and points as text.
#pragma once

#include <google/protobuf/util/json_util.h>

#include <cstdio>
#include <string>

#include "hazmap/v1/common.pb.h"

namespace hazmap::cli {

inline std::string Json(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::util::JsonPrintOptions o;
  o.always_print_primitive_fields = true;
  o.preserve_proto_field_names = true;
  (void)google::protobuf::util::MessageToJsonString(m, &out, o);
  return out;
}

inline std::string Xyz(const hazmap::v1::Vec3& v) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "(%.2f, %.2f, %.2f)", v.x(), v.y(), v.z());
  return buf;
}

}  // namespace hazmap::cli
