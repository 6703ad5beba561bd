#include "cvtocc/experiments/grid_spec.h"

#include <algorithm>
#include <set>

#include <yaml-cpp/yaml.h>

#include "cvtocc/core/error.h"

namespace cvtocc::experiments {

namespace fs = std::filesystem;

std::string DatasetSpec::key() const {
  auto n = [](int v) { return v > 0 ? std::to_string(v) : std::string("p"); };
  return preset + "-w" + std::to_string(seed) + "-" + n(scenes) + "x" + n(frames) + "-v" + n(val_scenes);
}

namespace {

// A YAML reader that names the file and the dotted key in every error.
struct Reader {
  std::string file;

  [[noreturn]] void fail(const std::string& key, const std::string& what) const {
    throw input_error(file, ": ", key, ": ", what);
  }
  void expect_map(const YAML::Node& n, const std::string& key, const std::set<std::string>& allowed) const {
    if (!n.IsMap()) fail(key, "expected a mapping");
    for (const auto& kv : n) {
      const auto k = kv.first.as<std::string>();
      if (!allowed.count(k)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        fail(key.empty() ? k : key + "." + k, "unknown key (expected one of: " + list + ")");
      }
    }
  }
  template <class T>
  T scalar(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(key, "expected a single value");
    try {
      return n.as<T>();
    } catch (const YAML::Exception&) {
      fail(key, "wrong type ('" + n.Scalar() + "')");
    }
  }
  std::vector<std::string> strings(const YAML::Node& n, const std::string& key) const {
    if (!n.IsSequence()) fail(key, "expected a list");
    std::vector<std::string> out;
    for (size_t i = 0; i < n.size(); ++i) out.push_back(scalar<std::string>(n[i], key + "[" + std::to_string(i) + "]"));
    return out;
  }
  void dataset(const YAML::Node& n, const std::string& key, DatasetSpec& d) const {
    expect_map(n, key, {"preset", "seed", "scenes", "frames", "val_scenes"});
    if (n["preset"]) d.preset = scalar<std::string>(n["preset"], key + ".preset");
    if (n["seed"]) d.seed = scalar<uint64_t>(n["seed"], key + ".seed");
    if (n["scenes"]) d.scenes = scalar<int>(n["scenes"], key + ".scenes");
    if (n["frames"]) d.frames = scalar<int>(n["frames"], key + ".frames");
    if (n["val_scenes"]) d.val_scenes = scalar<int>(n["val_scenes"], key + ".val_scenes");
    if (d.scenes < 0 || d.frames < 0 || d.val_scenes < 0) fail(key, "scenes, frames and val_scenes must be >= 0");
  }
};

TableKind table_kind(const Reader& r, const std::string& s, const std::string& key) {
  if (s == "classes") return TableKind::Classes;
  if (s == "summary") return TableKind::Summary;
  if (s == "splits") return TableKind::Splits;
  if (s == "curve") return TableKind::Curve;
  if (s == "volume") return TableKind::Volume;
  if (s == "reliance") return TableKind::Reliance;
  if (s == "learning_curve") return TableKind::LearningCurve;
  r.fail(key, "expected classes, summary, splits, curve, volume, reliance or learning_curve, got '" + s + "'");
}

}  // namespace

namespace {
bool is_derived(const std::string& m) {
  return m.rfind("step:", 0) == 0 || m.rfind("history:", 0) == 0 || m.rfind("reliance:", 0) == 0;
}
}  // namespace

bool is_known_metric(const std::string& m) {
  // The derived names wrap one plain metric each: step:<N>:<m>, history:<a>:<m>, reliance:<a>:<m>.
  if (m.rfind("step:", 0) == 0) {
    const auto colon = m.find(':', 5);
    if (colon == std::string::npos || colon == 5) return false;
    for (size_t i = 5; i < colon; ++i) {
      if (m[i] < '0' || m[i] > '9') return false;
    }
    const std::string base = m.substr(colon + 1);
    return !is_derived(base) && is_known_metric(base);
  }
  for (const char* prefix : {"history:", "reliance:"}) {
    const std::string p = prefix;
    if (m.rfind(p, 0) != 0) continue;
    const auto colon = m.find(':', p.size());
    if (colon == std::string::npos) return false;
    const std::string ablation = m.substr(p.size(), colon - p.size());
    if (ablation != "copies" && ablation != "shuffled" && ablation != "none") return false;
    const std::string base = m.substr(colon + 1);
    return !is_derived(base) && is_known_metric(base);
  }
  static const std::set<std::string> known = {
      "miou",      "miou_nonfree", "occupied_iou",    "free_iou",         "near_miou",       "far_miou",
      "fast_miou", "slow_miou",    "occupied_volume", "free_as_occupied", "occupied_as_free", "rayiou"};
  return known.count(m) > 0 || (m.rfind("rayiou@", 0) == 0 && m.size() > 7) || (m.rfind("class:", 0) == 0 && m.size() > 6) ||
         (m.rfind("volume:", 0) == 0 && m.size() > 7);
}

const TierSpec& GridSpec::tier(const std::string& n) const {
  for (const auto& t : tiers) {
    if (t.name == n) return t;
  }
  std::string list;
  for (const auto& t : tiers) list += (list.empty() ? "" : ", ") + t.name;
  throw usage_error("--tier: ", file.string(), " has no tier '", n, "' (tiers: ", list, ")");
}

const CellSpec& GridSpec::cell(const std::string& n) const {
  for (const auto& c : cells) {
    if (c.name == n) return c;
  }
  throw input_error(file.string(), ": no cell '", n, "'");
}

const TableSpec& GridSpec::table(const std::string& n) const {
  for (const auto& t : tables) {
    if (t.name == n) return t;
  }
  std::string list;
  for (const auto& t : tables) list += (list.empty() ? "" : ", ") + t.name;
  throw usage_error("--table: ", file.string(), " has no table '", n, "' (tables: ", list, ")");
}

std::vector<std::string> GridSpec::cells_of(const std::vector<std::string>& names) const {
  std::set<std::string> wanted;
  for (const auto& t : tables) {
    if (names.empty() || std::find(names.begin(), names.end(), t.name) != names.end()) {
      wanted.insert(t.cells.begin(), t.cells.end());
    }
  }
  for (const auto& n : names) table(n);  // unknown names are usage errors
  std::vector<std::string> out;
  for (const auto& c : cells) {
    if (wanted.count(c.name)) out.push_back(c.name);
  }
  return out;
}

GridSpec load_grid_spec(const fs::path& file) {
  if (!fs::exists(file)) throw input_error(file.string(), ": no such grid file");
  YAML::Node root;
  try {
    root = YAML::LoadFile(file.string());
  } catch (const YAML::Exception& e) {
    throw input_error(file.string(), ": not valid YAML (", e.msg, " at line ", e.mark.line + 1, ")");
  }
  const Reader r{file.string()};
  r.expect_map(root, "", {"name", "title", "dataset", "tiers", "cells", "tables", "claims"});
  GridSpec g;
  g.file = file;
  const fs::path dir = file.has_parent_path() ? file.parent_path() : fs::path(".");
  if (!root["name"]) r.fail("name", "missing");
  g.name = r.scalar<std::string>(root["name"], "name");
  if (root["title"]) g.title = r.scalar<std::string>(root["title"], "title");
  if (root["dataset"]) r.dataset(root["dataset"], "dataset", g.dataset);

  if (!root["tiers"] || !root["tiers"].IsMap() || root["tiers"].size() == 0) r.fail("tiers", "expected a mapping of tiers");
  for (const auto& kv : root["tiers"]) {
    TierSpec t;
    t.name = kv.first.as<std::string>();
    const std::string key = "tiers." + t.name;
    r.expect_map(kv.second, key, {"seeds", "set", "dataset", "checkpoint_epochs"});
    if (!kv.second["seeds"] || !kv.second["seeds"].IsSequence() || kv.second["seeds"].size() == 0) {
      r.fail(key + ".seeds", "expected a non-empty list of seeds");
    }
    for (size_t i = 0; i < kv.second["seeds"].size(); ++i) {
      t.seeds.push_back(r.scalar<uint64_t>(kv.second["seeds"][i], key + ".seeds[" + std::to_string(i) + "]"));
    }
    if (kv.second["set"]) t.set = r.strings(kv.second["set"], key + ".set");
    if (kv.second["checkpoint_epochs"]) {
      const auto& e = kv.second["checkpoint_epochs"];
      if (!e.IsSequence()) r.fail(key + ".checkpoint_epochs", "expected a list of epochs");
      for (size_t i = 0; i < e.size(); ++i) {
        const auto epoch = r.scalar<int64_t>(e[i], key + ".checkpoint_epochs[" + std::to_string(i) + "]");
        if (epoch < 1 || (!t.checkpoint_epochs.empty() && epoch <= t.checkpoint_epochs.back())) {
          r.fail(key + ".checkpoint_epochs", "expected increasing epochs from 1");
        }
        t.checkpoint_epochs.push_back(epoch);
      }
    }
    t.dataset = g.dataset;
    if (kv.second["dataset"]) r.dataset(kv.second["dataset"], key + ".dataset", t.dataset);
    g.tiers.push_back(std::move(t));
  }

  if (!root["cells"] || !root["cells"].IsMap() || root["cells"].size() == 0) r.fail("cells", "expected a mapping of cells");
  for (const auto& kv : root["cells"]) {
    CellSpec c;
    c.name = kv.first.as<std::string>();
    const std::string key = "cells." + c.name;
    r.expect_map(kv.second, key, {"label", "config", "set", "attrs"});
    c.label = kv.second["label"] ? r.scalar<std::string>(kv.second["label"], key + ".label") : c.name;
    if (!kv.second["config"]) r.fail(key + ".config", "missing");
    c.config = dir / r.scalar<std::string>(kv.second["config"], key + ".config");
    if (!fs::exists(c.config)) r.fail(key + ".config", "no such file: " + c.config.string());
    if (kv.second["set"]) c.set = r.strings(kv.second["set"], key + ".set");
    if (kv.second["attrs"]) {
      if (!kv.second["attrs"].IsMap()) r.fail(key + ".attrs", "expected a mapping");
      for (const auto& a : kv.second["attrs"]) {
        c.attrs[a.first.as<std::string>()] = r.scalar<std::string>(a.second, key + ".attrs." + a.first.as<std::string>());
      }
    }
    g.cells.push_back(std::move(c));
  }
  auto check_cell = [&](const std::string& name, const std::string& key) {
    for (const auto& c : g.cells) {
      if (c.name == name) return;
    }
    r.fail(key, "no cell '" + name + "' in cells");
  };

  if (root["tables"]) {
    if (!root["tables"].IsMap()) r.fail("tables", "expected a mapping of tables");
    for (const auto& kv : root["tables"]) {
      TableSpec t;
      t.name = kv.first.as<std::string>();
      const std::string key = "tables." + t.name;
      r.expect_map(kv.second, key, {"title", "note", "kind", "cells", "columns", "x", "x_label", "series", "paper"});
      t.title = kv.second["title"] ? r.scalar<std::string>(kv.second["title"], key + ".title") : t.name;
      if (kv.second["note"]) t.note = r.scalar<std::string>(kv.second["note"], key + ".note");
      if (!kv.second["kind"]) r.fail(key + ".kind", "missing");
      t.kind = table_kind(r, r.scalar<std::string>(kv.second["kind"], key + ".kind"), key + ".kind");
      if (kv.second["cells"]) t.cells = r.strings(kv.second["cells"], key + ".cells");
      if (kv.second["columns"]) t.columns = r.strings(kv.second["columns"], key + ".columns");
      if (t.kind == TableKind::LearningCurve) {
        for (const auto& m : t.columns) {
          if (!is_known_metric(m)) r.fail(key + ".columns", "unknown metric '" + m + "'");
        }
      }
      if (t.kind == TableKind::Curve) {
        if (!kv.second["x"] || !kv.second["series"] || !kv.second["series"].IsMap()) {
          r.fail(key, "a curve needs x and a mapping of series");
        }
        t.x = r.scalar<std::string>(kv.second["x"], key + ".x");
        t.x_label = kv.second["x_label"] ? r.scalar<std::string>(kv.second["x_label"], key + ".x_label") : t.x;
        for (const auto& s : kv.second["series"]) {
          const auto label = s.first.as<std::string>();
          auto cells = r.strings(s.second, key + ".series." + label);
          for (const auto& c : cells) {
            if (std::find(t.cells.begin(), t.cells.end(), c) == t.cells.end()) t.cells.push_back(c);
          }
          t.series.emplace_back(label, std::move(cells));
        }
      }
      if (t.cells.empty()) r.fail(key + ".cells", "expected at least one cell");
      for (size_t i = 0; i < t.cells.size(); ++i) check_cell(t.cells[i], key + ".cells[" + std::to_string(i) + "]");
      if (kv.second["paper"]) {
        if (!kv.second["paper"].IsMap()) r.fail(key + ".paper", "expected cell -> metric -> value");
        for (const auto& p : kv.second["paper"]) {
          const auto cell = p.first.as<std::string>();
          const std::string pk = key + ".paper." + cell;
          check_cell(cell, pk);
          if (!p.second.IsMap()) r.fail(pk, "expected metric -> value");
          for (const auto& m : p.second) {
            const auto metric = m.first.as<std::string>();
            if (!is_known_metric(metric)) r.fail(pk + "." + metric, "unknown metric");
            t.paper[cell][metric] = r.scalar<double>(m.second, pk + "." + metric);
          }
        }
      }
      g.tables.push_back(std::move(t));
    }
  }

  if (root["claims"]) {
    if (!root["claims"].IsSequence()) r.fail("claims", "expected a list");
    for (size_t i = 0; i < root["claims"].size(); ++i) {
      const auto& n = root["claims"][i];
      const std::string key = "claims[" + std::to_string(i) + "]";
      r.expect_map(n, key, {"text", "table", "terms"});
      ClaimSpec c;
      if (!n["text"] || !n["terms"]) r.fail(key, "a claim needs text and terms");
      c.text = r.scalar<std::string>(n["text"], key + ".text");
      if (n["table"]) c.table = r.scalar<std::string>(n["table"], key + ".table");
      if (!n["terms"].IsSequence() || n["terms"].size() == 0) r.fail(key + ".terms", "expected a list of [coef, cell, metric]");
      for (size_t k = 0; k < n["terms"].size(); ++k) {
        const auto& t = n["terms"][k];
        const std::string tk = key + ".terms[" + std::to_string(k) + "]";
        if (!t.IsSequence() || (t.size() != 3 && t.size() != 4)) r.fail(tk, "expected [coef, cell, metric] or [coef, cell, metric, grid file]");
        ClaimTerm term{r.scalar<double>(t[0], tk + "[0]"), r.scalar<std::string>(t[1], tk + "[1]"),
                       r.scalar<std::string>(t[2], tk + "[2]"), "", ""};
        if (t.size() == 4) {
          term.grid_file = dir / r.scalar<std::string>(t[3], tk + "[3]");
          // Grids that name each other in their claims would load each other forever.
          static thread_local std::set<std::string> loading;
          const std::string self = fs::weakly_canonical(file).string(), other_key = fs::weakly_canonical(term.grid_file).string();
          if (loading.count(other_key)) r.fail(tk + "[3]", "grids " + file.string() + " and " + term.grid_file.string() +
                                                   " name each other in their claims");
          loading.insert(self);
          GridSpec other;
          try {
            other = load_grid_spec(term.grid_file);
          } catch (...) {
            loading.erase(self);
            throw;
          }
          loading.erase(self);
          if (other.name == g.name) r.fail(tk + "[3]", "names this grid itself");
          bool found = false;
          for (const auto& oc : other.cells) found = found || oc.name == term.cell;
          if (!found) r.fail(tk + "[1]", "grid " + term.grid_file.string() + " has no cell '" + term.cell + "'");
          term.grid = other.name;
        } else {
          check_cell(term.cell, tk + "[1]");
        }
        if (!is_known_metric(term.metric)) r.fail(tk + "[2]", "unknown metric '" + term.metric + "'");
        c.terms.push_back(term);
      }
      g.claims.push_back(std::move(c));
    }
  }
  for (const auto& c : g.claims) {
    if (!c.table.empty()) {
      bool found = false;
      for (const auto& t : g.tables) found = found || t.name == c.table;
      if (!found) r.fail("claims", "claim '" + c.text + "' names no table '" + c.table + "'");
    }
  }
  return g;
}

}  // namespace cvtocc::experiments
