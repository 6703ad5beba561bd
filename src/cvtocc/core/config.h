// Typed configuration. Config structs are plain structs with in-class defaults; each has a member
//   void visit(ConfigVisitor& v);
// that names every field once, with its documentation:
//   field(v, "voxel_size", voxel_size, "edge of a cubic voxel in metres");
//   v.check(voxel_size > 0, "voxel_size", "must be positive");
// An option's documentation is its visit() doc string, one per option, printed beside it in every resolved
// config; the struct members carry no second copy.
// The same visit() fills the struct from YAML (strictly: unknown keys and wrong types are errors naming the
// file and key), writes the resolved config back as commented YAML, and compares configs. YAML itself stays
// out of this header (see config_yaml.h).
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <utility>
#include <vector>

namespace cvtocc {

class ConfigVisitor {
 public:
  virtual ~ConfigVisitor() = default;
  virtual void value(const char* key, bool& v, const char* doc) = 0;
  virtual void value(const char* key, int64_t& v, const char* doc) = 0;
  virtual void value(const char* key, double& v, const char* doc) = 0;
  virtual void value(const char* key, std::string& v, const char* doc) = 0;
  virtual void value(const char* key, std::vector<int64_t>& v, const char* doc) = 0;
  virtual void value(const char* key, std::vector<double>& v, const char* doc) = 0;
  virtual void value(const char* key, std::vector<std::string>& v, const char* doc) = 0;
  /// A string restricted to `choices` (enums go through this).
  virtual void choice(const char* key, std::string& v, const std::vector<std::string>& choices,
                      const char* doc) = 0;
  /// A nested struct: `body` visits its fields.
  virtual void section(const char* key, const std::function<void(ConfigVisitor&)>& body, const char* doc) = 0;
  /// Reports an invalid value of `key` (in the current section). The reader throws an Error naming the file
  /// and the key; other visitors ignore it.
  virtual void fail(const char* key, const std::string& message) = 0;
  /// fail(key, message) unless cond.
  void check(bool cond, const char* key, const std::string& message) {
    if (!cond) fail(key, message);
  }
};

// ---- field(): one spelling for every supported type ------------------------------------------------------

inline void field(ConfigVisitor& v, const char* key, bool& x, const char* doc) { v.value(key, x, doc); }
inline void field(ConfigVisitor& v, const char* key, int64_t& x, const char* doc) { v.value(key, x, doc); }
inline void field(ConfigVisitor& v, const char* key, double& x, const char* doc) { v.value(key, x, doc); }
inline void field(ConfigVisitor& v, const char* key, std::string& x, const char* doc) { v.value(key, x, doc); }
inline void field(ConfigVisitor& v, const char* key, std::vector<int64_t>& x, const char* doc) {
  v.value(key, x, doc);
}
inline void field(ConfigVisitor& v, const char* key, std::vector<double>& x, const char* doc) {
  v.value(key, x, doc);
}
inline void field(ConfigVisitor& v, const char* key, std::vector<std::string>& x, const char* doc) {
  v.value(key, x, doc);
}

void field(ConfigVisitor& v, const char* key, int& x, const char* doc);
void field(ConfigVisitor& v, const char* key, float& x, const char* doc);
void field(ConfigVisitor& v, const char* key, std::vector<int>& x, const char* doc);

/// A fixed-length list of numbers (a range, a voxel size per axis).
template <class T, std::size_t N>
void field(ConfigVisitor& v, const char* key, std::array<T, N>& x, const char* doc) {
  using Wide = std::conditional_t<std::is_integral_v<T>, int64_t, double>;
  std::vector<Wide> tmp(x.begin(), x.end());
  v.value(key, tmp, doc);
  if (tmp.size() != N) {
    v.fail(key, "expected a list of " + std::to_string(N) + " numbers, got " + std::to_string(tmp.size()));
    return;
  }
  for (std::size_t i = 0; i < N; ++i) x[i] = static_cast<T>(tmp[i]);
}

/// A nested config struct with a visit() member.
template <class T>
auto field(ConfigVisitor& v, const char* key, T& x, const char* doc) -> decltype(x.visit(v), void()) {
  v.section(key, [&x](ConfigVisitor& inner) { x.visit(inner); }, doc);
}

/// An enum, spelled in YAML by the names in `table`.
template <class E>
void enum_field(ConfigVisitor& v, const char* key, E& x, const std::vector<std::pair<const char*, E>>& table,
                const char* doc) {
  std::vector<std::string> names;
  std::string current;
  for (const auto& [name, value] : table) {
    names.emplace_back(name);
    if (value == x) current = name;
  }
  v.choice(key, current, names, doc);
  for (const auto& [name, value] : table) {
    if (current == name) x = value;
  }
}

/// The name of an enum value in its table ("?" if absent).
template <class E>
const char* enum_name(E x, const std::vector<std::pair<const char*, E>>& table) {
  for (const auto& [name, value] : table) {
    if (value == x) return name;
  }
  return "?";
}

}  // namespace cvtocc
