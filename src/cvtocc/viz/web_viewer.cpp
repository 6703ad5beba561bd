#include "cvtocc/viz/web_viewer.h"

#include <cstdio>
#include <fstream>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/data/dataset_stats.h"
#include "cvtocc/data/manifest.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/infer/prediction_files.h"
#include "cvtocc/viz/renders.h"
#include "cvtocc/viz/web_assets.h"

namespace cvtocc {

namespace fs = std::filesystem;

std::string base64_encode(const unsigned char* bytes, std::size_t n) {
  static const char* table = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((n + 2) / 3 * 4);
  for (std::size_t i = 0; i < n; i += 3) {
    const uint32_t b0 = bytes[i], b1 = i + 1 < n ? bytes[i + 1] : 0, b2 = i + 2 < n ? bytes[i + 2] : 0;
    const uint32_t v = (b0 << 16) | (b1 << 8) | b2;
    out += table[(v >> 18) & 63];
    out += table[(v >> 12) & 63];
    out += i + 1 < n ? table[(v >> 6) & 63] : '=';
    out += i + 2 < n ? table[v & 63] : '=';
  }
  return out;
}

std::string pack_voxels(const torch::Tensor& semantics, const torch::Tensor& valid, int64_t free_label) {
  CVTOCC_CHECK(semantics.dim() == 3, "pack_voxels: semantics must be [X, Y, Z], got ", semantics.sizes());
  CVTOCC_CHECK(semantics.numel() < (int64_t{1} << 26), "pack_voxels: the viewer packs at most 2^26 voxels, got ",
               semantics.numel());
  const auto s = semantics.to(torch::kUInt8).contiguous();
  torch::Tensor v;
  if (valid.defined()) {
    CVTOCC_CHECK(valid.sizes() == semantics.sizes(), "pack_voxels: valid ", valid.sizes(), " must match ", semantics.sizes());
    v = valid.to(torch::kBool).contiguous();
  }
  const uint8_t* sp = s.data_ptr<uint8_t>();
  const bool* vp = v.defined() ? v.data_ptr<bool>() : nullptr;
  std::vector<unsigned char> bytes;
  for (int64_t n = 0; n < s.numel(); ++n) {
    if (sp[n] == free_label) continue;
    CVTOCC_CHECK(sp[n] < 32, "pack_voxels: the viewer shows classes 0..31, got ", static_cast<int>(sp[n]));
    const uint32_t word = (static_cast<uint32_t>(n) << 6) | ((vp == nullptr || vp[n]) ? 32u : 0u) | sp[n];
    for (int b = 0; b < 4; ++b) bytes.push_back(static_cast<unsigned char>((word >> (8 * b)) & 0xff));
  }
  return base64_encode(bytes.data(), bytes.size());
}

namespace {

std::string hex_colour(const std::array<uint8_t, 3>& bgr) {
  char buf[8];
  std::snprintf(buf, sizeof(buf), "#%02x%02x%02x", bgr[2], bgr[1], bgr[0]);
  return buf;
}

// The optical centre and the four image corners 3 m in front of the camera, in the ego frame.
nlohmann::json frustum(const CameraFrame& cam, double depth = 3.0) {
  const Mat4 k_inv = cam.intrinsics.inverse();
  const auto& R = cam.sensor2ego.rotation();
  const Vec3 c = cam.sensor2ego.translation();
  std::vector<double> out{c.x, c.y, c.z};
  const double W = static_cast<double>(cam.width), H = static_cast<double>(cam.height);
  for (const auto& [u, v] : std::vector<std::pair<double, double>>{{0, 0}, {W, 0}, {W, H}, {0, H}}) {
    const Vec3 d{k_inv(0, 0) * u + k_inv(0, 1) * v + k_inv(0, 2), k_inv(1, 0) * u + k_inv(1, 1) * v + k_inv(1, 2),
                 k_inv(2, 0) * u + k_inv(2, 1) * v + k_inv(2, 2)};
    const double s = depth / d.z;  // points at camera depth `depth`
    out.push_back(c.x + s * (R[0] * d.x + R[1] * d.y + R[2] * d.z));
    out.push_back(c.y + s * (R[3] * d.x + R[4] * d.y + R[5] * d.z));
    out.push_back(c.z + s * (R[6] * d.x + R[7] * d.y + R[8] * d.z));
  }
  return out;
}

void write_bytes(const fs::path& file, const unsigned char* data, std::size_t n) {
  std::ofstream f(file, std::ios::binary);
  f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(n));
  if (!f) throw input_error(file.string(), ": cannot write");
}

}  // namespace

namespace {

ViewerSummary write_viewer_folder(const ViewerOptions& opts) {
  const WebAsset* three = nullptr;
  for (const auto& a : web_assets()) {
    if (std::string(a.name) == "three.min.js") three = &a;
  }
  if (three == nullptr) {
    throw usage_error("view: this build has no three.js (src/cvtocc/viz/web/node_modules was missing at configure "
                      "time): run `npm ci --prefix src/cvtocc/viz/web` (make deps does) and build again");
  }
  if (fs::exists(opts.out) && !opts.overwrite) {
    throw usage_error("view: ", opts.out.string(), " exists (give --force to replace it)");
  }
  const Manifest m = load_manifest(opts.data);
  const Scene* scene = nullptr;
  if (opts.scene.empty()) {
    const auto scenes = m.scenes_of(opts.split);
    if (scenes.empty()) throw input_error(opts.data.string(), ": split '", opts.split, "' has no scenes (give --scene)");
    scene = scenes.front();
  } else {
    scene = &m.scene(opts.scene);
  }
  const VoxelGrid grid(m.grid);
  const auto C = static_cast<int64_t>(m.classes.size());
  const auto palette = class_palette(m.label_format, C);
  if (!opts.pred_dir.empty() && !fs::is_directory(opts.pred_dir)) {
    throw input_error(opts.pred_dir.string(), ": no such prediction folder");
  }

  StagedFolder staged(opts.out);
  const fs::path root = staged.path();
  fs::create_directories(root / "images");
  ViewerSummary summary;
  summary.scene = scene->name;
  nlohmann::json frames = nlohmann::json::array();
  std::vector<bool> present(static_cast<size_t>(C), false);
  const auto note_classes = [&](const torch::Tensor& v) {
    const auto counts = torch::bincount(v.flatten().to(torch::kLong), {}, C);
    for (int64_t c = 0; c < C; ++c) present[static_cast<size_t>(c)] = present[static_cast<size_t>(c)] || counts[c].item<int64_t>() > 0;
  };
  for (const Frame* fp : frames_in_time_order(*scene)) {
    const Frame& f = *fp;
    if (opts.max_frames > 0 && summary.frames >= opts.max_frames) break;
    if (f.label.empty()) continue;  // the viewer compares with the ground truth
    const auto labels = read_occ_labels(m.resolve(f.label), m.label_format, grid.dims(), C, opts.masks);
    nlohmann::json j = {{"index", f.index}, {"timestamp_us", f.timestamp_us}};
    j["gt"] = pack_voxels(labels.semantics, labels.valid, m.free_label);
    note_classes(labels.semantics);
    summary.gt_voxels += (labels.semantics != m.free_label).sum().item<int64_t>();
    if (!opts.pred_dir.empty()) {
      const auto pred = read_prediction(prediction_path(opts.pred_dir, scene->name, f.index), grid.dims(), C);
      j["pred"] = pack_voxels(pred, labels.valid, m.free_label);
      note_classes(pred);
      summary.pred_voxels += (pred != m.free_label).sum().item<int64_t>();
    } else {
      j["pred"] = nullptr;
    }
    nlohmann::json images = nlohmann::json::array(), frusta = nlohmann::json::array();
    for (size_t c = 0; c < f.cameras.size(); ++c) {
      const CameraFrame& cam = f.cameras[c];
      frusta.push_back(frustum(cam));
      if (!opts.images) continue;
      const fs::path src = m.resolve(cam.image);
      if (!fs::is_regular_file(src)) throw input_error(src.string(), ": camera image not found");
      const std::string name = "images/" + std::to_string(f.index) + "_" + m.cameras[c] + src.extension().string();
      fs::copy_file(src, root / name, fs::copy_options::overwrite_existing);
      images.push_back({{"camera", m.cameras[c]}, {"file", name}});
    }
    j["images"] = images;
    j["frusta"] = frusta;
    frames.push_back(j);
    ++summary.frames;
  }
  if (summary.frames == 0) throw input_error(opts.data.string(), ": scene '", scene->name, "' has no labelled frames");

  nlohmann::json classes = nlohmann::json::array();
  for (int64_t c = 0; c < C; ++c) {
    classes.push_back({{"name", m.classes[c]}, {"color", hex_colour(palette[c])}, {"present", bool(present[c])}});
  }
  const BuildInfo info = build_info();
  const nlohmann::json data = {
      {"format", "cvtocc-viewer"},
      {"version", 1},
      {"dataset", m.dataset},
      {"data_path", opts.data.string()},
      {"pred_dir", opts.pred_dir.string()},
      {"method", opts.method},
      {"scene", scene->name},
      {"mask_policy", opts.masks.describe(m.label_format)},
      {"grid", {{"range", m.grid.point_cloud_range}, {"voxel_size", m.grid.voxel_size}, {"dims", grid.dims()}}},
      {"classes", classes},
      {"free_label", m.free_label},
      // A mid-size car on the ground about the ego origin (the Waymo vehicle frame's origin is near the rear axle).
      {"ego", {{"length", 4.8}, {"width", 2.1}, {"height", 1.6}, {"centre", {1.3, 0.0, 0.8}}}},
      {"frames", frames},
      {"cvtocc", info.version + " " + info.commit},
  };
  const std::string js = "// Written by cvtocc view.\nwindow.CVTOCC_DATA = " + data.dump() + ";\n";
  summary.bytes = static_cast<int64_t>(js.size());
  write_bytes(root / "data.js", reinterpret_cast<const unsigned char*>(js.data()), js.size());
  for (const auto& a : web_assets()) write_bytes(root / a.name, a.data, a.size);
  staged.commit(/*replace_existing=*/true);  // --force: the earlier viewer goes as a whole, no stale frames
  return summary;
}

}  // namespace

ViewerSummary write_viewer(const ViewerOptions& opts) {
  const bool existed = fs::exists(opts.out);
  try {
    return write_viewer_folder(opts);
  } catch (...) {
    // StagedFolder creates `out` to stage inside it: a failed first write leaves no empty viewer folder.
    std::error_code ignored;
    if (!existed) fs::remove_all(opts.out, ignored);
    throw;
  }
}

}  // namespace cvtocc
