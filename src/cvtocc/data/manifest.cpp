#include "cvtocc/data/manifest.h"

#include <cmath>
#include <set>

#include <nlohmann/json.hpp>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"

namespace cvtocc {

namespace fs = std::filesystem;
using nlohmann::json;

const char* label_format_name(LabelFormat f) {
  return f == LabelFormat::Occ3dWaymo ? "occ3d-waymo" : "occ3d-nuscenes";
}

const std::vector<std::string>& occ3d_waymo_classes() {
  static const std::vector<std::string> names = {
      "GENERAL_OBJECT", "VEHICLE", "PEDESTRIAN",  "SIGN",     "BICYCLIST",  "TRAFFIC_LIGHT", "POLE", "CONSTRUCTION_CONE",
      "BICYCLE",        "MOTORCYCLE", "BUILDING", "VEGETATION", "TREE_TRUNK", "ROAD",        "WALKABLE", "FREE"};
  return names;
}

const std::vector<std::array<uint8_t, 3>>& waymo_class_colors_bgr() {
  static const std::vector<std::array<uint8_t, 3>> colors = {
      {0, 0, 0},       {230, 120, 0},  {60, 20, 220},   {0, 220, 220},  {142, 0, 255},  {30, 170, 250},
      {153, 153, 153}, {0, 100, 255},  {230, 0, 255},   {90, 0, 200},   {70, 70, 70},   {35, 142, 107},
      {0, 75, 110},    {128, 64, 128}, {232, 35, 244},  {255, 255, 255}};
  return colors;
}

const std::vector<std::string>& occ3d_nuscenes_classes() {
  static const std::vector<std::string> names = {
      "others",  "barrier",   "bicycle", "bus",     "car",     "construction_vehicle", "motorcycle", "pedestrian",
      "traffic_cone", "trailer", "truck", "driveable_surface", "other_flat", "sidewalk", "terrain", "manmade",
      "vegetation", "free"};
  return names;
}

std::vector<const Scene*> Manifest::scenes_of(const std::string& split) const {
  std::vector<const Scene*> out;
  for (const auto& s : scenes) {
    if (split.empty() || s.split == split) out.push_back(&s);
  }
  return out;
}

int64_t Manifest::num_frames(const std::string& split) const {
  int64_t n = 0;
  for (const auto* s : scenes_of(split)) n += static_cast<int64_t>(s->frames.size());
  return n;
}

const Scene& Manifest::scene(const std::string& name) const {
  for (const auto& s : scenes) {
    if (s.name == name) return s;
  }
  throw input_error((root / "manifest.json").string(), ": no scene named '", name, "'");
}

namespace {

/// Reads typed values out of a JSON object, naming the place on error.
class Fields {
 public:
  Fields(const json& j, std::string where) : j_(j), where_(std::move(where)) {
    if (!j_.is_object()) fail("", "expected an object");
  }
  [[noreturn]] void fail(const std::string& key, const std::string& msg) const {
    throw input_error(where_, key.empty() ? "" : ": " + key, ": ", msg);
  }
  const json& at(const std::string& key) const {
    auto it = j_.find(key);
    if (it == j_.end()) fail(key, "missing");
    return *it;
  }
  bool has(const std::string& key) const { return j_.contains(key); }
  std::string str(const std::string& key) const {
    const auto& v = at(key);
    if (!v.is_string()) fail(key, "expected a string");
    return v.get<std::string>();
  }
  int64_t integer(const std::string& key) const {
    const auto& v = at(key);
    if (!v.is_number_integer()) fail(key, "expected an integer");
    return v.get<int64_t>();
  }
  std::vector<double> numbers(const std::string& key, size_t n1, size_t n2 = 0) const {
    const auto& v = at(key);
    if (!v.is_array() || (v.size() != n1 && (n2 == 0 || v.size() != n2))) {
      fail(key, "expected a list of " + std::to_string(n1) + (n2 ? " or " + std::to_string(n2) : "") + " numbers");
    }
    std::vector<double> out;
    for (const auto& x : v) {
      if (!x.is_number()) fail(key, "expected numbers");
      out.push_back(x.get<double>());
    }
    return out;
  }
  std::vector<std::string> strings(const std::string& key) const {
    const auto& v = at(key);
    if (!v.is_array()) fail(key, "expected a list of strings");
    std::vector<std::string> out;
    for (const auto& x : v) {
      if (!x.is_string()) fail(key, "expected a list of strings");
      out.push_back(x.get<std::string>());
    }
    return out;
  }
  const std::string& where() const { return where_; }

 private:
  const json& j_;
  std::string where_;
};

std::array<double, 16> to16(const std::vector<double>& v) {
  std::array<double, 16> a{};
  std::copy(v.begin(), v.end(), a.begin());
  return a;
}

RigidTransform rigid(const Fields& f, const std::string& key) {
  try {
    return RigidTransform::from_row_major(to16(f.numbers(key, 16)));
  } catch (Error& e) {
    throw e.add_context(f.where() + ": " + key);
  }
}

json mat_json(const Mat4& m) { return json(std::vector<double>(m.row_major().begin(), m.row_major().end())); }

}  // namespace

Manifest parse_manifest(const std::string& text, const std::string& what, const fs::path& root) {
  json j;
  try {
    j = json::parse(text);
  } catch (const std::exception& e) {
    throw input_error(what, ": not valid JSON: ", e.what());
  }
  Fields top(j, what);
  if (top.str("format") != kManifestFormat) top.fail("format", std::string("expected \"") + kManifestFormat + "\"");
  Manifest m;
  m.root = root;
  m.version = static_cast<int>(top.integer("version"));
  if (m.version != kManifestVersion) {
    top.fail("version", "this cvtocc reads version " + std::to_string(kManifestVersion) + ", got " +
                            std::to_string(m.version));
  }
  m.dataset = top.str("dataset");
  const std::string lf = top.str("label_format");
  if (lf == "occ3d-waymo") {
    m.label_format = LabelFormat::Occ3dWaymo;
  } else if (lf == "occ3d-nuscenes") {
    m.label_format = LabelFormat::Occ3dNuscenes;
  } else {
    top.fail("label_format", "expected occ3d-waymo or occ3d-nuscenes, got '" + lf + "'");
  }
  {
    Fields g(top.at("grid"), what + ": grid");
    const auto r = g.numbers("point_cloud_range", 6);
    const auto v = g.numbers("voxel_size", 3);
    std::copy(r.begin(), r.end(), m.grid.point_cloud_range.begin());
    std::copy(v.begin(), v.end(), m.grid.voxel_size.begin());
    try {
      VoxelGrid check(m.grid);
    } catch (Error& e) {
      throw e.add_context(what);
    }
  }
  m.classes = top.strings("classes");
  m.free_label = top.integer("free_label");
  if (m.classes.size() < 2 || m.free_label < 0 || m.free_label >= static_cast<int64_t>(m.classes.size())) {
    top.fail("free_label", "must index into classes (" + std::to_string(m.classes.size()) + " names)");
  }
  // Occ3D puts free last, and so do cvtocc's losses, metrics and prediction files.
  if (m.free_label != static_cast<int64_t>(m.classes.size()) - 1) {
    top.fail("free_label", "must be the last class (" + std::to_string(m.classes.size() - 1) + " of " +
                               std::to_string(m.classes.size()) + " names), got " + std::to_string(m.free_label));
  }
  m.cameras = top.strings("cameras");
  if (m.cameras.empty()) top.fail("cameras", "expected at least one camera");
  const auto& scenes = top.at("scenes");
  if (!scenes.is_array()) top.fail("scenes", "expected a list");
  std::set<std::string> names;
  for (size_t si = 0; si < scenes.size(); ++si) {
    Fields sf(scenes[si], what + ": scenes[" + std::to_string(si) + "]");
    Scene s;
    s.name = sf.str("name");
    s.split = sf.str("split");
    if (s.name.empty() || s.name.find('/') != std::string::npos) sf.fail("name", "must be a non-empty folder name");
    if (!names.insert(s.name).second) sf.fail("name", "duplicate scene name '" + s.name + "'");
    const auto& frames = sf.at("frames");
    if (!frames.is_array() || frames.empty()) sf.fail("frames", "expected a non-empty list");
    for (size_t fi = 0; fi < frames.size(); ++fi) {
      Fields ff(frames[fi], what + ": scene " + s.name + " frame #" + std::to_string(fi));
      Frame f;
      f.index = ff.integer("index");
      if (!s.frames.empty() && f.index <= s.frames.back().index) {
        ff.fail("index", "frames must be in increasing index order");
      }
      f.timestamp_us = ff.integer("timestamp");
      f.ego2global = rigid(ff, "ego2global");
      f.label = ff.has("label") ? ff.str("label") : "";
      const auto& cams = ff.at("cameras");
      if (!cams.is_array() || cams.size() != m.cameras.size()) {
        ff.fail("cameras", "expected " + std::to_string(m.cameras.size()) + " cameras");
      }
      for (size_t ci = 0; ci < cams.size(); ++ci) {
        Fields cf(cams[ci], ff.where() + " camera " + m.cameras[ci]);
        CameraFrame c;
        c.image = cf.str("image");
        const auto k = cf.numbers("intrinsics", 16, 9);
        if (k.size() == 9) {
          std::array<double, 9> a{};
          std::copy(k.begin(), k.end(), a.begin());
          c.intrinsics = Mat4::from_3x3(a);
        } else {
          c.intrinsics = Mat4::from_row_major(to16(k));
        }
        c.sensor2ego = rigid(cf, "sensor2ego");
        const auto size = cf.numbers("image_size", 2);
        for (const double d : size) {
          // Checked as doubles: a huge number would not survive the conversion to an integer.
          if (!(d >= 1 && d <= 1e6) || d != std::floor(d)) {
            cf.fail("image_size", "expected positive [width, height], whole numbers of at most 1000000 pixels");
          }
        }
        c.width = static_cast<int64_t>(size[0]);
        c.height = static_cast<int64_t>(size[1]);
        f.cameras.push_back(std::move(c));
      }
      s.frames.push_back(std::move(f));
    }
    m.scenes.push_back(std::move(s));
  }
  return m;
}

Manifest load_manifest(const fs::path& path) {
  if (!fs::exists(path)) throw input_error(path.string(), ": no such dataset folder or manifest file");
  const fs::path file = fs::is_directory(path) ? path / "manifest.json" : path;
  if (!fs::exists(file)) throw input_error(file.string(), ": no dataset manifest here");
  return parse_manifest(read_text_file(file), file.string(), file.parent_path());
}

std::string manifest_to_json(const Manifest& m) {
  json j;
  j["format"] = kManifestFormat;
  j["version"] = m.version;
  j["dataset"] = m.dataset;
  j["label_format"] = label_format_name(m.label_format);
  j["grid"] = {{"point_cloud_range", m.grid.point_cloud_range}, {"voxel_size", m.grid.voxel_size}};
  j["classes"] = m.classes;
  j["free_label"] = m.free_label;
  j["cameras"] = m.cameras;
  json scenes = json::array();
  for (const auto& s : m.scenes) {
    json frames = json::array();
    for (const auto& f : s.frames) {
      json cams = json::array();
      for (const auto& c : f.cameras) {
        cams.push_back({{"image", c.image},
                        {"intrinsics", mat_json(c.intrinsics)},
                        {"sensor2ego", mat_json(c.sensor2ego.matrix())},
                        {"image_size", {c.width, c.height}}});
      }
      json fj = {{"index", f.index}, {"timestamp", f.timestamp_us}, {"ego2global", mat_json(f.ego2global.matrix())}};
      if (!f.label.empty()) fj["label"] = f.label;
      fj["cameras"] = std::move(cams);
      frames.push_back(std::move(fj));
    }
    scenes.push_back({{"name", s.name}, {"split", s.split}, {"frames", std::move(frames)}});
  }
  j["scenes"] = std::move(scenes);
  return j.dump(1) + "\n";
}

void save_manifest(const Manifest& m, const fs::path& folder) {
  const std::string text = manifest_to_json(m);
  parse_manifest(text, (folder / "manifest.json").string(), folder);  // the same validation as reading
  write_text_atomically(folder / "manifest.json", text);
}

}  // namespace cvtocc
