// YAML front end of the typed configs (config.h).
//
//   _base_: ../base/waymo.yaml      # a path relative to this file, or a list of them; bases may chain
//   grid:
//     voxel_size: 0.4
//
// A file's keys are merged over its bases: mappings merge key by key, everything else replaces; a mapping
// with `_delete_: true` replaces the base's mapping instead of merging. `--set a.b.c=value` overrides (the
// value is YAML: `3`, `true`, `[1, 2, 3]`, `text`) apply last. Filling a struct is strict: an unknown key, a
// wrong type or an invalid value is an input Error naming the file that set the key and the dotted key.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "cvtocc/core/config.h"

namespace cvtocc {

class ConfigDocument {
 public:
  /// An empty document: filling keeps every default.
  ConfigDocument();
  ~ConfigDocument();
  ConfigDocument(const ConfigDocument&);
  ConfigDocument& operator=(const ConfigDocument&);

  /// Reads `file` and its _base_ chain (cycles, missing bases and YAML syntax errors are input Errors).
  static ConfigDocument load(const std::filesystem::path& file);
  /// Parses YAML text; `origin` names it in errors. _base_ paths resolve against `base_dir`.
  static ConfigDocument parse(const std::string& yaml_text, const std::string& origin,
                              const std::filesystem::path& base_dir = ".");

  /// Applies one "dotted.key=value" override (a usage Error if malformed).
  void set(const std::string& assignment);
  void set_all(const std::vector<std::string>& assignments);
  /// The scalar at dotted `key` ("" where the key is absent or not a scalar).
  std::string scalar(const std::string& key) const;
  /// Whether dotted `key` is present.
  bool has(const std::string& key) const;
  /// Removes dotted `key` (a value or a whole section; nothing where it is absent): how a reader of an older
  /// schema drops the keys that schema wrote but never read.
  void erase(const std::string& key);

  /// Fills the fields that `body` visits from this document, strictly.
  void fill(const std::function<void(ConfigVisitor&)>& body) const;

  /// The files read, bases before the files that inherit them.
  const std::vector<std::string>& files() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Commented YAML of the fields that `body` visits (their current values).
std::string config_to_yaml(const std::function<void(ConfigVisitor&)>& body, bool with_docs = true);

// ---- typed conveniences for structs with a visit() member --------------------------------------------------

template <class T>
void fill_config(const ConfigDocument& doc, T& cfg) {
  doc.fill([&cfg](ConfigVisitor& v) { cfg.visit(v); });
}

/// Defaults, then `file` (if not empty), then `overrides`.
template <class T>
T load_config(const std::filesystem::path& file, const std::vector<std::string>& overrides = {}) {
  ConfigDocument doc = file.empty() ? ConfigDocument() : ConfigDocument::load(file);
  doc.set_all(overrides);
  T cfg;
  fill_config(doc, cfg);
  return cfg;
}

template <class T>
std::string to_yaml(T cfg, bool with_docs = true) {
  return config_to_yaml([&cfg](ConfigVisitor& v) { cfg.visit(v); }, with_docs);
}

/// Field-by-field equality through the YAML form.
template <class T>
bool config_equal(const T& a, const T& b) {
  return to_yaml(a, false) == to_yaml(b, false);
}

}  // namespace cvtocc
