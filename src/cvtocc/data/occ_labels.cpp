#include "cvtocc/data/occ_labels.h"

#include "cvtocc/core/error.h"
#include "cvtocc/data/npy.h"

namespace cvtocc {

void MaskPolicy::visit(ConfigVisitor& v) {
  field(v, "use_camera_mask", use_camera_mask,
        "count only camera-visible voxels: Waymo final_voxel_state, nuScenes mask_camera (Occ3D default: on)");
  field(v, "use_lidar_mask", use_lidar_mask,
        "count only LiDAR-visible voxels: Waymo origin_voxel_state, nuScenes mask_lidar (default: off)");
  field(v, "use_infov_mask", use_infov_mask,
        "Waymo: count only voxels in some camera's frustum, the infov mask (nuScenes has none: ignored there; "
        "default: on)");
}

std::string MaskPolicy::describe(LabelFormat format) const {
  std::string s;
  auto add = [&](const char* name) { s += (s.empty() ? "" : " & ") + std::string(name); };
  if (format == LabelFormat::Occ3dWaymo) {
    if (use_infov_mask) add("infov");
    if (use_camera_mask) add("final_voxel_state (camera)");
    if (use_lidar_mask) add("origin_voxel_state (lidar)");
  } else {
    if (use_camera_mask) add("mask_camera");
    if (use_lidar_mask) add("mask_lidar");
  }
  return s.empty() ? "all voxels" : s;
}

namespace {

const std::vector<torch::ScalarType> kIntegerTypes = {torch::kUInt8, torch::kInt32, torch::kInt64};
const std::vector<torch::ScalarType> kMaskTypes = {torch::kBool, torch::kUInt8, torch::kInt32, torch::kInt64,
                                                   torch::kFloat32, torch::kFloat64};

torch::Tensor mask(const NpzReader& npz, const char* key, const std::vector<int64_t>& shape) {
  return npz.get(key, shape, kMaskTypes) != 0;  // numpy's astype(bool)
}

}  // namespace

OccupancyLabels read_occ_labels(const std::filesystem::path& file, LabelFormat format,
                                const std::array<int64_t, 3>& dims, int64_t num_classes, const MaskPolicy& policy) {
  const NpzReader npz = NpzReader::open(file);
  const std::vector<int64_t> shape(dims.begin(), dims.end());
  OccupancyLabels out;
  torch::Tensor raw;
  const int64_t free_label = num_classes - 1;
  if (format == LabelFormat::Occ3dWaymo) {
    raw = npz.get("voxel_label", shape, kIntegerTypes).to(torch::kInt64);
    const auto is_free = raw == kWaymoFileFreeLabel;
    const auto bad = (~is_free) & ((raw < 0) | (raw >= free_label));
    if (bad.any().item<bool>()) {
      const int64_t v = raw.masked_select(bad)[0].item<int64_t>();
      throw input_error(file.string(), ": member voxel_label: value ", v, " outside 0..", free_label - 1, " and ",
                        kWaymoFileFreeLabel, " (free)");
    }
    raw = torch::where(is_free, torch::full_like(raw, free_label), raw);
    out.infov = mask(npz, "infov", shape);
    out.camera = mask(npz, "final_voxel_state", shape);
    out.lidar = mask(npz, "origin_voxel_state", shape);
  } else {
    raw = npz.get("semantics", shape, kIntegerTypes).to(torch::kInt64);
    const auto bad = (raw < 0) | (raw > free_label);
    if (bad.any().item<bool>()) {
      const int64_t v = raw.masked_select(bad)[0].item<int64_t>();
      throw input_error(file.string(), ": member semantics: value ", v, " outside 0..", free_label);
    }
    out.camera = mask(npz, "mask_camera", shape);
    out.lidar = mask(npz, "mask_lidar", shape);
    out.infov = torch::ones(shape, torch::kBool);
  }
  out.semantics = raw.to(torch::kUInt8);
  out.valid = torch::ones(shape, torch::kBool);
  if (policy.use_camera_mask) out.valid &= out.camera;
  if (policy.use_lidar_mask) out.valid &= out.lidar;
  if (policy.use_infov_mask && format == LabelFormat::Occ3dWaymo) out.valid &= out.infov;
  return out;
}

void write_occ3d_waymo_labels(const std::filesystem::path& file, const torch::Tensor& semantics, int64_t free_label,
                              const torch::Tensor& infov, const torch::Tensor& camera, const torch::Tensor& lidar) {
  auto labels = semantics.to(torch::kUInt8).clone();
  labels.masked_fill_(semantics == free_label, static_cast<int64_t>(kWaymoFileFreeLabel));
  save_npz(file, {{"voxel_label", labels},
                  {"infov", infov.to(torch::kUInt8)},
                  {"origin_voxel_state", lidar.to(torch::kUInt8)},
                  {"final_voxel_state", camera.to(torch::kUInt8)}});
}

}  // namespace cvtocc
