#include "cvtocc/core/config_yaml.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "cvtocc/core/error.h"

namespace cvtocc {
namespace fs = std::filesystem;

namespace {

using Provenance = std::map<std::string, std::string>;  // dotted key -> file (or "--set") that set it

std::string join_key(const std::string& prefix, const std::string& key) {
  return prefix.empty() ? key : prefix + "." + key;
}

void erase_below(Provenance& prov, const std::string& path) {
  const std::string lo = path + ".";
  for (auto it = prov.lower_bound(lo); it != prov.end() && it->first.compare(0, lo.size(), lo) == 0;) {
    it = prov.erase(it);
  }
}

/// Records `origin` for path and, when node is a mapping, for everything inside it.
void mark(Provenance& prov, const std::string& path, const YAML::Node& node, const std::string& origin) {
  prov[path] = origin;
  if (node.IsMap()) {
    for (const auto& kv : node) mark(prov, join_key(path, kv.first.Scalar()), kv.second, origin);
  }
}

bool is_delete_map(const YAML::Node& node) {
  if (!node.IsMap() || !node["_delete_"]) return false;
  const std::string s = node["_delete_"].Scalar();
  return s == "true" || s == "True" || s == "TRUE";
}

YAML::Node without_delete(const YAML::Node& node) {
  YAML::Node out = YAML::Clone(node);
  if (out.IsMap()) out.remove("_delete_");
  return out;
}

/// Merges src into dst (both mappings). Origins come from src_prov where it knows the key, else `origin`.
void merge(YAML::Node dst, const YAML::Node& src, const std::string& prefix, Provenance& dst_prov,
           const Provenance* src_prov, const std::string& origin) {
  for (const auto& kv : src) {
    const std::string key = kv.first.Scalar();
    if (prefix.empty() && key == "_base_") continue;
    const std::string path = join_key(prefix, key);
    auto origin_of = [&](const std::string& p) {
      if (src_prov) {
        auto it = src_prov->find(p);
        if (it != src_prov->end()) return it->second;
      }
      return origin;
    };
    const YAML::Node& value = kv.second;
    const YAML::Node& const_dst = dst;
    const YAML::Node existing = const_dst[key];
    if (value.IsMap() && existing.IsDefined() && existing.IsMap() && !is_delete_map(value)) {
      merge(dst[key], value, path, dst_prov, src_prov, origin);
      if (!dst_prov.count(path)) dst_prov[path] = origin_of(path);
      continue;
    }
    dst[key] = value.IsMap() ? without_delete(value) : YAML::Clone(value);
    erase_below(dst_prov, path);
    if (src_prov) {
      dst_prov[path] = origin_of(path);
      if (value.IsMap()) {
        // Keep the finer origins the source knew.
        const std::string lo = path + ".";
        for (auto it = src_prov->lower_bound(lo); it != src_prov->end() && it->first.compare(0, lo.size(), lo) == 0;
             ++it) {
          dst_prov[it->first] = it->second;
        }
      }
    } else {
      mark(dst_prov, path, dst[key], origin);
    }
  }
}

/// Rejects what YAML allows but a config cannot mean: a key given twice in one mapping (yaml-cpp would keep one
/// of them without a word), a non-scalar key, and a node that contains itself through an alias to its own
/// anchor (`a: &x [*x]`, which no merge or reader could walk to its end).
void check_tree(const YAML::Node& node, const std::string& path, const std::string& origin,
                std::vector<YAML::Node>& enclosing) {
  if (!node.IsMap() && !node.IsSequence()) return;
  for (const auto& e : enclosing) {
    if (e.is(node)) {
      throw input_error(origin, ": ", path.empty() ? "the top level" : path,
                        " contains itself (a YAML alias to its own anchor) at line ", node.Mark().line + 1);
    }
  }
  enclosing.push_back(node);
  if (node.IsMap()) {
    std::set<std::string> seen;
    for (const auto& kv : node) {
      if (!kv.first.IsScalar()) {
        throw input_error(origin, ": ", path.empty() ? "the top level" : path, ": expected scalar keys, got a ",
                          kv.first.IsMap() ? "mapping" : "list", " at line ", kv.first.Mark().line + 1);
      }
      const std::string key = kv.first.Scalar();
      const std::string child = join_key(path, key);
      if (!seen.insert(key).second) {
        throw input_error(origin, ": duplicate key '", child, "' at line ", kv.first.Mark().line + 1);
      }
      check_tree(kv.second, child, origin, enclosing);
    }
  } else {
    for (std::size_t i = 0; i < node.size(); ++i) {
      check_tree(node[i], path + "[" + std::to_string(i) + "]", origin, enclosing);
    }
  }
  enclosing.pop_back();
}

YAML::Node parse_yaml(const std::string& text, const std::string& origin) {
  YAML::Node node;
  try {
    node = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw input_error(origin, ": invalid YAML at line ", e.mark.line + 1, ", column ", e.mark.column + 1, ": ",
                      e.msg);
  }
  if (!node || node.IsNull()) return YAML::Node(YAML::NodeType::Map);
  if (!node.IsMap()) throw input_error(origin, ": expected a mapping of keys at the top level");
  std::vector<YAML::Node> enclosing;
  check_tree(node, "", origin, enclosing);
  return node;
}

struct Resolved {
  YAML::Node tree{YAML::NodeType::Map};
  Provenance prov;
};

Resolved resolve(const YAML::Node& node, const std::string& origin, const fs::path& base_dir,
                 std::vector<std::string>& stack, std::vector<std::string>& files);

Resolved resolve_file(const fs::path& file, const std::string& referrer, std::vector<std::string>& stack,
                      std::vector<std::string>& files) {
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) {
    if (referrer.empty()) throw input_error(file.string(), ": config file not found");
    throw input_error(referrer, ": _base_ file not found: ", file.string());
  }
  const std::string canonical = fs::weakly_canonical(file, ec).string();
  if (std::find(stack.begin(), stack.end(), canonical) != stack.end()) {
    std::string chain;
    for (const auto& s : stack) chain += fs::path(s).filename().string() + " -> ";
    throw input_error(referrer.empty() ? file.string() : referrer, ": _base_ inheritance cycle: ", chain,
                      fs::path(canonical).filename().string());
  }
  std::string text;
  {
    std::ifstream in(file, std::ios::binary);
    if (!in) throw input_error(file.string(), ": cannot open");
    std::ostringstream buf;
    buf << in.rdbuf();
    text = buf.str();
  }
  stack.push_back(canonical);
  Resolved out = resolve(parse_yaml(text, file.string()), file.string(), file.parent_path(), stack, files);
  stack.pop_back();
  return out;
}

Resolved resolve(const YAML::Node& node, const std::string& origin, const fs::path& base_dir,
                 std::vector<std::string>& stack, std::vector<std::string>& files) {
  Resolved out;
  if (const YAML::Node base = node["_base_"]) {
    std::vector<std::string> bases;
    if (base.IsScalar()) {
      bases.push_back(base.Scalar());
    } else if (base.IsSequence()) {
      for (const auto& b : base) {
        if (!b.IsScalar()) throw input_error(origin, ": _base_: expected a path or a list of paths");
        bases.push_back(b.Scalar());
      }
    } else {
      throw input_error(origin, ": _base_: expected a path or a list of paths");
    }
    for (const auto& b : bases) {
      const fs::path p = fs::path(b).is_absolute() ? fs::path(b) : base_dir / b;
      Resolved r = resolve_file(p, origin, stack, files);
      merge(out.tree, r.tree, "", out.prov, &r.prov, p.string());
    }
  }
  merge(out.tree, node, "", out.prov, nullptr, origin);
  files.push_back(origin);
  return out;
}

// ---- scalar parsing ---------------------------------------------------------------------------------------

std::string describe(const YAML::Node& n) {
  if (!n || n.IsNull()) return "null";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a mapping";
  return "'" + n.Scalar() + "'";
}

bool parse_bool(const std::string& s, bool& out) {
  if (s == "true" || s == "True" || s == "TRUE") return out = true, true;
  if (s == "false" || s == "False" || s == "FALSE") return out = false, true;
  return false;
}

bool parse_int(std::string s, int64_t& out) {
  if (!s.empty() && s[0] == '+') s.erase(0, 1);
  const char* end = s.data() + s.size();
  auto [ptr, ec] = std::from_chars(s.data(), end, out);
  return ec == std::errc() && ptr == end && !s.empty();
}

bool parse_double(const std::string& s, double& out) {
  if (s == ".inf" || s == ".Inf" || s == "+.inf") return out = std::numeric_limits<double>::infinity(), true;
  if (s == "-.inf" || s == "-.Inf") return out = -std::numeric_limits<double>::infinity(), true;
  if (s == ".nan" || s == ".NaN") return out = std::numeric_limits<double>::quiet_NaN(), true;
  if (s.empty()) return false;
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size();
}

// ---- the strict reader --------------------------------------------------------------------------------------

class Reader : public ConfigVisitor {
 public:
  Reader(const YAML::Node& node, std::string prefix, const Provenance& prov, std::string fallback_origin)
      : node_(node), prefix_(std::move(prefix)), prov_(prov), fallback_(std::move(fallback_origin)) {
    if (!node_.IsMap() && !node_.IsNull()) {
      throw input_error(origin(prefix_), ": ", prefix_, ": expected a mapping of keys, got ", describe(node_));
    }
  }

  void value(const char* key, bool& v, const char* doc) override {
    scalar(key, "true or false", [&](const std::string& s) { return parse_bool(s, v); });
  }
  void value(const char* key, int64_t& v, const char* doc) override {
    scalar(key, "an integer", [&](const std::string& s) { return parse_int(s, v); });
  }
  // Every number of a config is finite: no option means anything at .inf or .nan, and a learning rate, a loss
  // weight or a scale of either would run to the end and report wrong numbers.
  void value(const char* key, double& v, const char* doc) override {
    std::string nonfinite;
    scalar(key, "a number", [&](const std::string& s) {
      if (!parse_double(s, v)) return false;
      if (!std::isfinite(v)) nonfinite = s;
      return true;
    });
    if (!nonfinite.empty()) fail(key, "expected a finite number, got '" + nonfinite + "'");
  }
  void value(const char* key, std::string& v, const char* doc) override {
    scalar(key, "a string", [&](const std::string& s) { return v = s, true; });
  }
  void value(const char* key, std::vector<int64_t>& v, const char* doc) override {
    list(key, "integers", v, [](const std::string& s, int64_t& x) { return parse_int(s, x); });
  }
  void value(const char* key, std::vector<double>& v, const char* doc) override {
    std::string nonfinite;
    std::size_t item = 0;
    list(key, "numbers", v, [&](const std::string& s, double& x) {
      if (!parse_double(s, x)) return false;
      if (!std::isfinite(x) && nonfinite.empty()) nonfinite = s;
      if (nonfinite.empty()) ++item;
      return true;
    });
    if (!nonfinite.empty()) {
      fail(key, "item " + std::to_string(item) + ": expected a finite number, got '" + nonfinite + "'");
    }
  }
  void value(const char* key, std::vector<std::string>& v, const char* doc) override {
    list(key, "strings", v, [](const std::string& s, std::string& x) { return x = s, true; });
  }
  void choice(const char* key, std::string& v, const std::vector<std::string>& choices, const char* doc) override {
    std::string parsed = v;
    scalar(key, "a string", [&](const std::string& s) { return parsed = s, true; });
    if (std::find(choices.begin(), choices.end(), parsed) == choices.end()) {
      std::string list;
      for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
      fail(key, "expected one of " + list + ", got '" + parsed + "'");
    }
    v = parsed;
  }
  void section(const char* key, const std::function<void(ConfigVisitor&)>& body, const char* doc) override {
    const auto child = lookup(key);
    Reader inner(child ? *child : YAML::Node(), join_key(prefix_, key), prov_, fallback_);
    body(inner);
    inner.finish();
  }
  void fail(const char* key, const std::string& message) override {
    const std::string path = join_key(prefix_, key);
    throw input_error(origin(path), ": ", path, ": ", message);
  }

  /// Every key present in this mapping must have been visited.
  void finish() const {
    if (!node_.IsMap()) return;
    for (const auto& kv : node_) {
      const std::string key = kv.first.Scalar();
      if (known_.count(key)) continue;
      const std::string path = join_key(prefix_, key);
      std::string known;
      for (const auto& k : order_) known += (known.empty() ? "" : ", ") + k;
      throw input_error(origin(path), ": unknown key '", path, "'",
                        known.empty() ? std::string() : " (" + (prefix_.empty() ? "top level" : prefix_) + " has: " + known + ")");
    }
  }

 private:
  /// The value of key in this mapping, or nothing when the key is absent.
  std::optional<YAML::Node> lookup(const char* key) {
    if (known_.insert(key).second) order_.emplace_back(key);
    if (!node_.IsMap()) return std::nullopt;
    const YAML::Node& map = node_;
    const YAML::Node found = map[key];
    if (!found.IsDefined()) return std::nullopt;
    return found;
  }

  template <class Parse>
  void scalar(const char* key, const char* expected, Parse&& parse) {
    const auto found = lookup(key);
    if (!found) return;
    const YAML::Node& n = *found;
    if (!n.IsScalar() || !parse(n.Scalar())) fail(key, std::string("expected ") + expected + ", got " + describe(n));
  }

  template <class T, class Parse>
  void list(const char* key, const char* what, std::vector<T>& v, Parse&& parse) {
    const auto found = lookup(key);
    if (!found) return;
    const YAML::Node& n = *found;
    if (!n.IsSequence()) fail(key, std::string("expected a list of ") + what + ", got " + describe(n));
    std::vector<T> out;
    for (std::size_t i = 0; i < n.size(); ++i) {
      T x{};
      if (!n[i].IsScalar() || !parse(n[i].Scalar(), x)) {
        fail(key, std::string("item ") + std::to_string(i) + ": expected " + what + ", got " + describe(n[i]));
      }
      out.push_back(std::move(x));
    }
    v = std::move(out);
  }

  std::string origin(const std::string& path) const {
    for (std::string p = path;;) {
      auto it = prov_.find(p);
      if (it != prov_.end()) return it->second;
      const auto dot = p.rfind('.');
      if (dot == std::string::npos) break;
      p.erase(dot);
    }
    return fallback_;
  }

  YAML::Node node_;
  std::string prefix_;
  const Provenance& prov_;
  std::string fallback_;
  std::set<std::string> known_;
  std::vector<std::string> order_;
};

// ---- the writer -------------------------------------------------------------------------------------------

std::string yaml_scalar(const std::string& s) {
  YAML::Emitter e;
  e << s;
  return e.c_str();
}

std::string yaml_number(double x) {
  if (std::isnan(x)) return ".nan";
  if (std::isinf(x)) return x > 0 ? ".inf" : "-.inf";
  char buf[64];
  auto [ptr, ec] = std::to_chars(buf, buf + sizeof buf, x);
  std::string s(buf, ptr);
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

class Writer : public ConfigVisitor {
 public:
  Writer(std::ostringstream& out, int indent, bool docs) : out_(out), indent_(indent), docs_(docs) {}

  void value(const char* key, bool& v, const char* doc) override { line(key, v ? "true" : "false", doc); }
  void value(const char* key, int64_t& v, const char* doc) override { line(key, std::to_string(v), doc); }
  void value(const char* key, double& v, const char* doc) override { line(key, yaml_number(v), doc); }
  void value(const char* key, std::string& v, const char* doc) override { line(key, yaml_scalar(v), doc); }
  void value(const char* key, std::vector<int64_t>& v, const char* doc) override {
    line(key, join(v, [](int64_t x) { return std::to_string(x); }), doc);
  }
  void value(const char* key, std::vector<double>& v, const char* doc) override {
    line(key, join(v, [](double x) { return yaml_number(x); }), doc);
  }
  void value(const char* key, std::vector<std::string>& v, const char* doc) override {
    line(key, join(v, [](const std::string& x) { return yaml_scalar(x); }), doc);
  }
  void choice(const char* key, std::string& v, const std::vector<std::string>& choices, const char* doc) override {
    std::string text = doc ? doc : "";
    std::string list;
    for (const auto& c : choices) list += (list.empty() ? "" : " | ") + c;
    text += (text.empty() ? "" : " ") + std::string("(") + list + ")";
    line(key, yaml_scalar(v), text.c_str());
  }
  void section(const char* key, const std::function<void(ConfigVisitor&)>& body, const char* doc) override {
    out_ << std::string(indent_, ' ') << key << ":";
    if (docs_ && doc && *doc) out_ << "  # " << doc;
    out_ << "\n";
    Writer inner(out_, indent_ + 2, docs_);
    body(inner);
  }
  void fail(const char*, const std::string&) override {}

 private:
  template <class T, class F>
  static std::string join(const std::vector<T>& v, F&& f) {
    std::string s = "[";
    for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + f(v[i]);
    return s + "]";
  }
  void line(const char* key, const std::string& value, const char* doc) {
    out_ << std::string(indent_, ' ') << key << ": " << value;
    if (docs_ && doc && *doc) out_ << "  # " << doc;
    out_ << "\n";
  }
  std::ostringstream& out_;
  int indent_;
  bool docs_;
};

}  // namespace

// ---- ConfigDocument -----------------------------------------------------------------------------------------

struct ConfigDocument::Impl {
  YAML::Node tree{YAML::NodeType::Map};
  Provenance prov;
  std::vector<std::string> files;
  std::string fallback = "config defaults";
};

ConfigDocument::ConfigDocument() : impl_(std::make_unique<Impl>()) {}
ConfigDocument::~ConfigDocument() = default;
ConfigDocument::ConfigDocument(const ConfigDocument& other) : impl_(std::make_unique<Impl>(*other.impl_)) {
  impl_->tree = YAML::Clone(other.impl_->tree);
}
ConfigDocument& ConfigDocument::operator=(const ConfigDocument& other) {
  if (this != &other) {
    *impl_ = *other.impl_;
    impl_->tree = YAML::Clone(other.impl_->tree);
  }
  return *this;
}

ConfigDocument ConfigDocument::load(const fs::path& file) {
  ConfigDocument doc;
  std::vector<std::string> stack;
  Resolved r = resolve_file(file, "", stack, doc.impl_->files);
  doc.impl_->tree = r.tree;
  doc.impl_->prov = std::move(r.prov);
  doc.impl_->fallback = file.string();
  return doc;
}

ConfigDocument ConfigDocument::parse(const std::string& yaml_text, const std::string& origin,
                                     const fs::path& base_dir) {
  ConfigDocument doc;
  std::vector<std::string> stack;
  Resolved r = resolve(parse_yaml(yaml_text, origin), origin, base_dir, stack, doc.impl_->files);
  doc.impl_->tree = r.tree;
  doc.impl_->prov = std::move(r.prov);
  doc.impl_->fallback = origin;
  return doc;
}

namespace {
std::vector<std::string> dotted_parts(const std::string& key) {
  std::vector<std::string> parts;
  for (std::size_t start = 0;;) {
    const auto dot = key.find('.', start);
    parts.push_back(key.substr(start, dot - start));
    if (dot == std::string::npos) break;
    start = dot + 1;
  }
  return parts;
}

// The node at dotted `key`, or nothing where a part is absent or not a section.
std::optional<YAML::Node> node_at(const YAML::Node& tree, const std::string& key) {
  YAML::Node cursor;
  cursor.reset(tree);
  for (const auto& part : dotted_parts(key)) {
    if (!cursor.IsMap()) return std::nullopt;
    const YAML::Node& map = cursor;  // the const lookup, which never inserts the key
    const YAML::Node next = map[part];
    if (!next.IsDefined()) return std::nullopt;
    cursor.reset(next);
  }
  return cursor;
}
}  // namespace

std::string ConfigDocument::scalar(const std::string& key) const {
  const auto n = node_at(impl_->tree, key);
  return n && n->IsScalar() ? n->Scalar() : std::string();
}

bool ConfigDocument::has(const std::string& key) const { return node_at(impl_->tree, key).has_value(); }

void ConfigDocument::erase(const std::string& key) {
  const auto parts = dotted_parts(key);
  const auto dot = key.rfind('.');
  auto parent = dot == std::string::npos ? std::optional<YAML::Node>(impl_->tree) : node_at(impl_->tree, key.substr(0, dot));
  if (!parent || !parent->IsMap()) return;
  parent->remove(parts.back());
  // The provenance of the key and of everything under it goes with it.
  for (auto it = impl_->prov.begin(); it != impl_->prov.end();) {
    if (it->first == key || it->first.rfind(key + ".", 0) == 0) {
      it = impl_->prov.erase(it);
    } else {
      ++it;
    }
  }
}

void ConfigDocument::set(const std::string& assignment) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0) {
    throw usage_error("--set ", assignment, ": expected key.path=value");
  }
  const std::string path = assignment.substr(0, eq);
  const std::string text = assignment.substr(eq + 1);
  if (text.empty()) throw usage_error("--set ", assignment, ": missing value after '='");
  YAML::Node value;
  try {
    value = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw usage_error("--set ", assignment, ": invalid YAML value: ", e.msg);
  }
  try {
    std::vector<YAML::Node> enclosing;
    check_tree(value, path, "--set " + assignment, enclosing);
  } catch (const Error& e) {
    throw usage_error(e.message());
  }
  std::vector<std::string> parts;
  for (std::size_t start = 0;;) {
    const auto dot = path.find('.', start);
    parts.push_back(path.substr(start, dot - start));
    if (dot == std::string::npos) break;
    start = dot + 1;
  }
  YAML::Node cursor = impl_->tree;
  std::string walked;
  for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
    if (parts[i].empty()) throw usage_error("--set ", assignment, ": empty key in '", path, "'");
    walked = join_key(walked, parts[i]);
    YAML::Node next = cursor[parts[i]];
    if (!next || next.IsNull()) {
      cursor[parts[i]] = YAML::Node(YAML::NodeType::Map);
      next = cursor[parts[i]];
      impl_->prov[walked] = "--set";
    } else if (!next.IsMap()) {
      throw usage_error("--set ", assignment, ": '", walked, "' is a value, not a section");
    }
    cursor.reset(next);
  }
  if (parts.back().empty()) throw usage_error("--set ", assignment, ": empty key in '", path, "'");
  cursor[parts.back()] = value;
  erase_below(impl_->prov, path);
  mark(impl_->prov, path, value, "--set");
}

void ConfigDocument::set_all(const std::vector<std::string>& assignments) {
  for (const auto& a : assignments) set(a);
}

void ConfigDocument::fill(const std::function<void(ConfigVisitor&)>& body) const {
  Reader reader(impl_->tree, "", impl_->prov, impl_->fallback);
  body(reader);
  reader.finish();
}

const std::vector<std::string>& ConfigDocument::files() const { return impl_->files; }

std::string config_to_yaml(const std::function<void(ConfigVisitor&)>& body, bool with_docs) {
  std::ostringstream out;
  Writer writer(out, 0, with_docs);
  body(writer);
  return out.str();
}

}  // namespace cvtocc
