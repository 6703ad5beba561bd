#include "cvtocc/core/config.h"

#include <cmath>
#include <limits>

namespace cvtocc {

void field(ConfigVisitor& v, const char* key, int& x, const char* doc) {
  int64_t wide = x;
  v.value(key, wide, doc);
  if (wide < std::numeric_limits<int>::min() || wide > std::numeric_limits<int>::max()) {
    v.fail(key, "value " + std::to_string(wide) + " does not fit a 32-bit integer");
    return;
  }
  x = static_cast<int>(wide);
}

void field(ConfigVisitor& v, const char* key, float& x, const char* doc) {
  double wide = x;
  v.value(key, wide, doc);
  if (std::isfinite(wide) && std::abs(wide) > std::numeric_limits<float>::max()) {
    v.fail(key, "value does not fit a 32-bit float");
    return;
  }
  x = static_cast<float>(wide);
}

void field(ConfigVisitor& v, const char* key, std::vector<int>& x, const char* doc) {
  std::vector<int64_t> wide(x.begin(), x.end());
  v.value(key, wide, doc);
  std::vector<int> out;
  out.reserve(wide.size());
  for (const int64_t w : wide) {
    if (w < std::numeric_limits<int>::min() || w > std::numeric_limits<int>::max()) {
      v.fail(key, "value " + std::to_string(w) + " does not fit a 32-bit integer");
      return;
    }
    out.push_back(static_cast<int>(w));
  }
  x = std::move(out);
}

}  // namespace cvtocc
