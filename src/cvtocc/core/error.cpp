#include "cvtocc/core/error.h"

namespace cvtocc {

Error::Error(ErrorKind kind, std::string message)
    : std::runtime_error(message), kind_(kind), message_(std::move(message)) {
  rebuild();
}

Error& Error::add_context(std::string what) {
  context_.insert(context_.begin(), std::move(what));
  rebuild();
  return *this;
}

void Error::rebuild() {
  full_.clear();
  for (const auto& c : context_) {
    full_ += c;
    full_ += ": ";
  }
  full_ += message_;
  // One line: a message from a third-party library may carry newlines.
  for (char& ch : full_) {
    if (ch == '\n' || ch == '\r') ch = ' ';
  }
}

}  // namespace cvtocc
