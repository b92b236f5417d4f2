// The one status type of hazmap's core. Libraries below server/ return Status or
// Result<T>; server/grpc_status.cpp is the only place that maps it to grpc::Status.
#pragma once

#include <string>
#include <utility>
#include <variant>

namespace hazmap {

// Mirrors the gRPC codes hazmap uses, so the mapping is one-to-one.
enum class StatusCode {
  kOk,
  kCancelled,
  kInvalidArgument,
  kDeadlineExceeded,
  kNotFound,
  kAlreadyExists,
  kPermissionDenied,
  kResourceExhausted,
  kFailedPrecondition,
  kAborted,
  kOutOfRange,
  kInternal,
  kUnavailable,
  kDataLoss,
  kUnauthenticated,
};

const char* StatusCodeName(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return {}; }
  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  // "INVALID_ARGUMENT: message", or "OK".
  std::string ToString() const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

inline Status InvalidArgument(std::string m) {
  return {StatusCode::kInvalidArgument, std::move(m)};
}
inline Status NotFound(std::string m) { return {StatusCode::kNotFound, std::move(m)}; }
inline Status FailedPrecondition(std::string m) {
  return {StatusCode::kFailedPrecondition, std::move(m)};
}
inline Status OutOfRange(std::string m) { return {StatusCode::kOutOfRange, std::move(m)}; }
inline Status ResourceExhausted(std::string m) {
  return {StatusCode::kResourceExhausted, std::move(m)};
}
inline Status Internal(std::string m) { return {StatusCode::kInternal, std::move(m)}; }
inline Status Cancelled(std::string m) { return {StatusCode::kCancelled, std::move(m)}; }
inline Status DataLoss(std::string m) { return {StatusCode::kDataLoss, std::move(m)}; }

// A value or the Status that explains its absence. Never holds an OK status
// without a value.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::move(value)) {}  // NOLINT: implicit by design
  Result(Status status) : v_(std::move(status)) {
    if (std::get<Status>(v_).ok())
      v_ = Status(StatusCode::kInternal, "Result built from OK status");
  }

  bool ok() const { return std::holds_alternative<T>(v_); }
  const Status& status() const {
    static const Status kOk;
    return ok() ? kOk : std::get<Status>(v_);
  }
  T& value() & { return std::get<T>(v_); }
  const T& value() const& { return std::get<T>(v_); }
  T&& value() && { return std::get<T>(std::move(v_)); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::variant<T, Status> v_;
};

}  // namespace hazmap

// Returns early from the enclosing function when `expr` (a Status) is not OK.
#define HAZMAP_RETURN_IF_ERROR(expr)                 \
  do {                                               \
    ::hazmap::Status hazmap_status_ = (expr);        \
    if (!hazmap_status_.ok()) return hazmap_status_; \
  } while (false)

// Declares or assigns `lhs` from `expr` (a Result<T>), returning its Status
// from the enclosing function when it holds none. `lhs` may be a declaration
// (`HAZMAP_ASSIGN_OR_RETURN(Grid grid, OpenGrid(path));`) or a variable.
#define HAZMAP_ASSIGN_OR_RETURN(lhs, expr) \
  HAZMAP_ASSIGN_OR_RETURN_IMPL_(HAZMAP_STATUS_CONCAT_(hazmap_result_, __LINE__), lhs, expr)
#define HAZMAP_ASSIGN_OR_RETURN_IMPL_(result, lhs, expr) \
  auto result = (expr);                                  \
  if (!result.ok()) return result.status();              \
  lhs = std::move(result).value()
#define HAZMAP_STATUS_CONCAT_(a, b) HAZMAP_STATUS_CONCAT_INNER_(a, b)
#define HAZMAP_STATUS_CONCAT_INNER_(a, b) a##b
