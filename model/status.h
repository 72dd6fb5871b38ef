// Error values that cross module boundaries: a code and a message that names the input at fault.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <variant>

namespace mocap {

enum class StatusCode {
  kOk = 0,
  kInvalidArgument,  // the input is malformed: a file, a field, an option
  kNotFound,         // a named file, camera, joint or job does not exist
  kOutOfRange,       // a value or index outside what is allowed
  kFailedPrecondition,
  kDataLoss,  // a truncated or corrupt file
  kCancelled,
  kInternal,
  kUnavailable,
  kResourceExhausted,
  kAlreadyExists,
  kPermissionDenied,
  kUnauthenticated,
};

// Name of a code, e.g. "INVALID_ARGUMENT".
const char* StatusCodeName(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return Status(); }
  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  // "INVALID_ARGUMENT: intri.yml: camera 03: K_03: expected a 3x3 matrix".
  std::string ToString() const;
  // Returns a copy whose message is "prefix: message" (for adding context on the way up).
  Status WithContext(const std::string& prefix) const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

inline Status InvalidArgument(std::string m) {
  return {StatusCode::kInvalidArgument, std::move(m)};
}
inline Status NotFound(std::string m) { return {StatusCode::kNotFound, std::move(m)}; }
inline Status OutOfRange(std::string m) { return {StatusCode::kOutOfRange, std::move(m)}; }
inline Status DataLoss(std::string m) { return {StatusCode::kDataLoss, std::move(m)}; }
inline Status Internal(std::string m) { return {StatusCode::kInternal, std::move(m)}; }
inline Status Cancelled(std::string m) { return {StatusCode::kCancelled, std::move(m)}; }
inline Status FailedPrecondition(std::string m) {
  return {StatusCode::kFailedPrecondition, std::move(m)};
}

// A number for a message: up to 10 significant digits, e.g. "0.1", "1920", "1e-07".
std::string FormatNumber(double value);

// A value or the Status that explains why there is none.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : value_(std::move(value)) {}         // NOLINT(google-explicit-constructor)
  Result(Status status) : status_(std::move(status)) {  // NOLINT(google-explicit-constructor)
    if (status_.ok()) status_ = Internal("Result constructed from an OK status without a value");
  }

  bool ok() const { return value_.has_value(); }
  const Status& status() const { return status_; }
  T& value() & { return *value_; }
  const T& value() const& { return *value_; }
  T&& value() && { return std::move(*value_); }
  T* operator->() { return &*value_; }
  const T* operator->() const { return &*value_; }
  T& operator*() & { return *value_; }
  const T& operator*() const& { return *value_; }

 private:
  std::optional<T> value_;
  Status status_;
};

}  // namespace mocap

#define MOCAP_CONCAT_INNER_(a, b) a##b
#define MOCAP_CONCAT_(a, b) MOCAP_CONCAT_INNER_(a, b)

// Returns the status from the enclosing function if it is not OK.
#define MOCAP_RETURN_IF_ERROR(expr)                \
  do {                                             \
    ::mocap::Status mocap_status_ = (expr);        \
    if (!mocap_status_.ok()) return mocap_status_; \
  } while (false)

// MOCAP_ASSIGN_OR_RETURN(auto x, MakeX()): assigns the value or returns the status.
#define MOCAP_ASSIGN_OR_RETURN(lhs, expr) \
  MOCAP_ASSIGN_OR_RETURN_IMPL_(MOCAP_CONCAT_(mocap_result_, __LINE__), lhs, expr)
#define MOCAP_ASSIGN_OR_RETURN_IMPL_(tmp, lhs, expr) \
  auto tmp = (expr);                                 \
  if (!tmp.ok()) return tmp.status();                \
  lhs = std::move(tmp).value()
