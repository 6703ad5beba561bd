// The dataset manifest: `manifest.json` at the root of a dataset folder (docs/data.md). Every path in it is
// relative to that folder. The manifest stores cameras in the order the network consumes them and frames in
// time order; a scene's frames are the temporal neighbours (the manifest is the "pose file" of spec §1.2).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "cvtocc/geometry/camera.h"
#include "cvtocc/geometry/rigid_transform.h"
#include "cvtocc/geometry/voxel_grid.h"

namespace cvtocc {

inline constexpr const char* kManifestFormat = "cvtocc-dataset";
inline constexpr int kManifestVersion = 1;

/// How the label files of a dataset are laid out (spec §1.5, §1.8).
enum class LabelFormat {
  Occ3dWaymo,     ///< *_04.npz: voxel_label (free = 23), infov, final_voxel_state, origin_voxel_state
  Occ3dNuscenes,  ///< labels.npz: semantics (free = 17), mask_camera, mask_lidar
};
const char* label_format_name(LabelFormat f);

struct CameraFrame {
  std::string image;          ///< image file, relative to the dataset root
  Mat4 intrinsics;            ///< sensor -> image at the original image size
  RigidTransform sensor2ego;  ///< camera -> ego
  int64_t width = 0;          ///< original image width
  int64_t height = 0;         ///< original image height
};

struct Frame {
  int64_t index = 0;          ///< frame index within the scene (labels and predictions are named by it)
  int64_t timestamp_us = 0;   ///< microseconds
  RigidTransform ego2global;  ///< vehicle pose
  std::string label;          ///< label file, relative to the dataset root (may be empty for unlabelled frames)
  std::vector<CameraFrame> cameras;  ///< one per manifest camera, in manifest order
};

struct Scene {
  std::string name;   ///< unique; names the prediction folder
  std::string split;  ///< "train", "val", "test", ...
  std::vector<Frame> frames;
};

struct Manifest {
  int version = kManifestVersion;
  std::string dataset;  ///< free text: "occ3d-waymo", "occ3d-nuscenes", "synthetic-tiny", ...
  LabelFormat label_format = LabelFormat::Occ3dWaymo;
  GridConfig grid;
  std::vector<std::string> classes;  ///< training label space, free last (Waymo: 16, nuScenes: 18)
  int64_t free_label = 15;           ///< index of free in `classes`
  std::vector<std::string> cameras;  ///< camera names in network order
  std::vector<Scene> scenes;
  std::filesystem::path root;        ///< the folder holding manifest.json (set when loaded)

  std::filesystem::path resolve(const std::string& relative) const { return root / relative; }
  /// Scenes of one split, in manifest order ("" = all).
  std::vector<const Scene*> scenes_of(const std::string& split) const;
  int64_t num_frames(const std::string& split = "") const;
  const Scene& scene(const std::string& name) const;
};

/// Reads and validates `path` (a manifest.json or the folder holding one). Problems are input Errors naming
/// the file, the scene and the frame.
Manifest load_manifest(const std::filesystem::path& path);
/// Writes `m` as `folder/manifest.json` atomically (after validating it).
void save_manifest(const Manifest& m, const std::filesystem::path& folder);
/// The JSON text save_manifest writes.
std::string manifest_to_json(const Manifest& m);
/// Parses manifest JSON text; `what` names it in errors and `root` becomes Manifest::root.
Manifest parse_manifest(const std::string& text, const std::string& what, const std::filesystem::path& root);

/// The Occ3D class lists in training label space (free last).
const std::vector<std::string>& occ3d_waymo_classes();
const std::vector<std::string>& occ3d_nuscenes_classes();
/// The Occ3D-Waymo class colours (BGR), one per class of occ3d_waymo_classes(): previews and renders.
const std::vector<std::array<uint8_t, 3>>& waymo_class_colors_bgr();

}  // namespace cvtocc
