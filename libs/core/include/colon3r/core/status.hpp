// Status and Result<T>: the error type of every fallible Colon3R operation (I/O, parsing, DDS,
// configuration). A message names the file, field or topic, the value seen and what was expected:
//   "pose.txt line 17: expected 16 comma-separated numbers, got 12".
// Exceptions never cross a library boundary; only main() turns a Status into an exit code.
#pragma once

#include <optional>
#include <ostream>
#include <string>
#include <utility>
#include <variant>

namespace colon3r {

enum class StatusCode {
  kOk = 0,
  kInvalidArgument,    // a caller-supplied value violates a documented constraint
  kNotFound,           // a file, key, tensor or topic that should exist does not
  kAlreadyExists,      //
  kOutOfRange,         // an index or value outside its valid range
  kFailedPrecondition, // the system is not in the state the operation needs
  kDataLoss,           // a file is truncated, malformed or inconsistent with itself
  kUnimplemented,      //
  kUnavailable,        // a peer or device is not reachable (DDS, CUDA)
  kInternal,           // an invariant of a dependency failed (c10::Error, protobuf)
  kIoError,            // the operating system refused a read or write
};

// Name of a code ("INVALID_ARGUMENT"), for messages.
const char* StatusCodeName(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;  // OK
  Status(StatusCode code, std::string message);

  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  // "INVALID_ARGUMENT: <message>", or "OK".
  std::string ToString() const;

  // Returns a copy whose message is "<context>: <message>" (keeps the code); OK stays OK.
  Status WithContext(const std::string& context) const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

inline Status OkStatus() { return Status(); }
Status InvalidArgumentError(std::string message);
Status NotFoundError(std::string message);
Status OutOfRangeError(std::string message);
Status FailedPreconditionError(std::string message);
Status DataLossError(std::string message);
Status UnimplementedError(std::string message);
Status UnavailableError(std::string message);
Status InternalError(std::string message);
// An I/O error; appends strerror(errno_value) when errno_value != 0.
Status IoError(std::string message, int errno_value = 0);

std::ostream& operator<<(std::ostream& os, const Status& status);

// Result<T>: either a value or a non-OK Status.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : state_(std::move(value)) {}  // NOLINT: implicit by design
  Result(Status status) : state_(std::move(status)) {  // NOLINT: implicit by design
    if (std::get<Status>(state_).ok()) {
      state_ = Status(StatusCode::kInternal, "Result constructed from an OK Status");
    }
  }

  bool ok() const { return std::holds_alternative<T>(state_); }
  // OK when holding a value.
  Status status() const { return ok() ? Status() : std::get<Status>(state_); }

  // Precondition: ok(). Accessing the value of an error aborts with its message.
  const T& value() const& { CheckOk(); return std::get<T>(state_); }
  T& value() & { CheckOk(); return std::get<T>(state_); }
  T&& value() && { CheckOk(); return std::get<T>(std::move(state_)); }
  const T& operator*() const& { return value(); }
  T& operator*() & { return value(); }
  T&& operator*() && { return std::move(*this).value(); }
  const T* operator->() const { return &value(); }
  T* operator->() { return &value(); }

 private:
  void CheckOk() const;
  std::variant<Status, T> state_;
};

namespace internal {
[[noreturn]] void DieOnBadResultAccess(const Status& status);
inline const Status& AsStatus(const Status& s) { return s; }
template <typename T>
Status AsStatus(const Result<T>& r) { return r.status(); }
}  // namespace internal

template <typename T>
void Result<T>::CheckOk() const {
  if (!ok()) internal::DieOnBadResultAccess(std::get<Status>(state_));
}

}  // namespace colon3r

#define COLON3R_CONCAT_INNER_(a, b) a##b
#define COLON3R_CONCAT_(a, b) COLON3R_CONCAT_INNER_(a, b)

// Returns from the enclosing function when `expr` (a Status or Result) is not OK.
#define RETURN_IF_ERROR(expr)                                              \
  do {                                                                     \
    ::colon3r::Status colon3r_status_ = ::colon3r::internal::AsStatus(expr); \
    if (!colon3r_status_.ok()) return colon3r_status_;                     \
  } while (false)

// ASSIGN_OR_RETURN(auto x, MakeX()); declares/assigns x or returns the error.
#define ASSIGN_OR_RETURN(lhs, expr) \
  COLON3R_ASSIGN_OR_RETURN_IMPL_(COLON3R_CONCAT_(colon3r_result_, __LINE__), lhs, expr)
#define COLON3R_ASSIGN_OR_RETURN_IMPL_(result, lhs, expr) \
  auto result = (expr);                                   \
  if (!result.ok()) return result.status();               \
  lhs = std::move(result).value()
