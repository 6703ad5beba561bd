// The one exception type of cvtocc. Every failure that a user can cause (bad usage, bad input files, bad
// configs) is an Error with a kind and a chain of context ("while reading configs/x.yaml"); the app catches
// it once, prints what() on one line and exits with exit_code().
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace cvtocc {

enum class ErrorKind {
  Usage,     ///< the command line is wrong (exit code 2)
  Input,     ///< a file, config or dataset is wrong (exit code 1)
  Internal,  ///< a broken invariant inside cvtocc (exit code 1; a bug report is welcome)
  Stopped,   ///< stopped by a signal after saving what it needs to continue (exit code 75, core/stop_request.h)
};

class Error : public std::runtime_error {
 public:
  Error(ErrorKind kind, std::string message);

  ErrorKind kind() const noexcept { return kind_; }
  /// The message without context.
  const std::string& message() const noexcept { return message_; }
  /// Outermost context first.
  const std::vector<std::string>& context() const noexcept { return context_; }
  /// Prepends a context ("reading manifest.json") and returns *this, for rethrowing.
  Error& add_context(std::string what);
  /// 2 for usage errors, 75 for a stop on a signal (kExitStopped), 1 otherwise.
  int exit_code() const noexcept { return kind_ == ErrorKind::Usage ? 2 : kind_ == ErrorKind::Stopped ? 75 : 1; }
  /// "context: context: message" on one line.
  const char* what() const noexcept override { return full_.c_str(); }

 private:
  void rebuild();
  ErrorKind kind_;
  std::string message_;
  std::vector<std::string> context_;
  std::string full_;
};

namespace detail {
template <class... Args>
std::string concat(Args&&... args) {
  std::ostringstream out;
  (out << ... << std::forward<Args>(args));
  return out.str();
}
}  // namespace detail

/// Builds an input error from streamable parts: input_error(path, ": expected ", n, " frames").
template <class... Args>
Error input_error(Args&&... args) {
  return Error(ErrorKind::Input, detail::concat(std::forward<Args>(args)...));
}
template <class... Args>
Error usage_error(Args&&... args) {
  return Error(ErrorKind::Usage, detail::concat(std::forward<Args>(args)...));
}
/// A command stopped by a signal once its state is saved: stopped_error("stopped by SIGTERM after step ", n).
template <class... Args>
Error stopped_error(Args&&... args) {
  return Error(ErrorKind::Stopped, detail::concat(std::forward<Args>(args)...));
}
template <class... Args>
Error internal_error(Args&&... args) {
  return Error(ErrorKind::Internal, detail::concat(std::forward<Args>(args)...));
}

/// Runs f(); an Error escaping it gets `what` as outer context; other std::exceptions become Input errors
/// with that context (for third-party throwers such as yaml-cpp or nlohmann::json).
template <class F>
decltype(auto) with_context(const std::string& what, F&& f) {
  try {
    return std::forward<F>(f)();
  } catch (Error& e) {
    e.add_context(what);
    throw;
  } catch (const std::exception& e) {
    throw Error(ErrorKind::Input, e.what()).add_context(what);
  }
}

}  // namespace cvtocc

/// Input check: CVTOCC_CHECK(n > 0, path, ": expected at least one frame, got ", n);
#define CVTOCC_CHECK(cond, ...)                                  \
  do {                                                           \
    if (!(cond)) throw ::cvtocc::input_error(__VA_ARGS__);       \
  } while (0)

/// Invariant check for cvtocc's own logic.
#define CVTOCC_INTERNAL_CHECK(cond, ...)                                                         \
  do {                                                                                           \
    if (!(cond))                                                                                 \
      throw ::cvtocc::internal_error(__FILE__, ":", __LINE__, ": ", #cond, " failed: ", ##__VA_ARGS__); \
  } while (0)
