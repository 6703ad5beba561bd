// RayIoU (SparseOcc, Liu et al., ECCV 2024; the metric of the 2024 Occupancy challenge), beside the voxel mIoU.
//
// Per frame, LiDAR-like query rays start at the sensor positions of the scene's frames moved into the current
// ego frame (at most 8, evenly spaced, kept within the grid). Each ray is cast through the binarised ground
// truth and the binarised prediction (first non-free voxel, 3-D DDA); rays whose ground truth hits nothing
// are dropped. A kept ray counts for class c in the ground truth when its ground-truth hit is c, in the
// prediction when its predicted hit is c, and is a true positive of c at threshold τ when both are c and the
// two hit depths differ by less than τ. RayIoU@τ is the mean over the headline classes of TP / (GT + P − TP);
// RayIoU is the mean over τ ∈ {1, 2, 4} m. The constants and their reasons are in docs/metrics.md.
#pragma once

#include <array>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/types.h>

#include "cvtocc/config/run_config.h"
#include "cvtocc/data/manifest.h"
#include "cvtocc/geometry/voxel_grid.h"

namespace cvtocc {

/// The constants of one evaluation, resolved from the config and the dataset's label format.
struct RayProtocol {
  std::string sensor;              ///< "waymo", "nuscenes" or "custom"
  Vec3 sensor_offset;              ///< ray origin in each frame's ego frame
  double pitch_max = 0.0;          ///< radians above the horizon the pitch series must reach
  std::vector<double> thresholds;  ///< metres
  int64_t max_origins = 8;
  double origin_margin = 1.0;
  bool field_of_view_only = true;
};
RayProtocol ray_protocol(const RayIouConfig& cfg, LabelFormat format);

/// SparseOcc's pitch series: −(π/2 − atan(k + 1)) for k = 0..9 (−45° ever more finely towards the horizon),
/// then extended by its last step until a pitch is at least `pitch_max` (that one included).
std::vector<double> ray_pitches(double pitch_max);
/// Unit directions, pitch-major: every pitch at azimuths 0°, 1°, …, 359° (x forward, y left, z up).
std::vector<Vec3> ray_directions(const std::vector<double>& pitches);

/// The ray origins of frame `frame_index` of `scene`: the sensor (sensor_offset in each frame's ego frame) of
/// every frame of the scene, in the ego frame of `frame_index`, kept when |x| and |y| lie origin_margin inside
/// the grid; more than max_origins are thinned to max_origins evenly spaced ones (numpy's round of linspace,
/// as SparseOcc). The frames are taken in time order (timestamp, then index), whatever their order on disk.
std::vector<Vec3> ray_origins(const Scene& scene, int64_t frame_index, const VoxelGrid& grid, const RayProtocol& p);

/// The first non-free voxel along a ray: its class and linear index, and the distance from the origin at
/// which the ray enters it. A ray that leaves the grid without a hit gets the free class, voxel −1 and the
/// distance at which it leaves (0 if it never enters). Origins outside the grid are fine.
struct RayHit {
  int64_t label = 0;
  int64_t voxel = -1;
  double depth = 0.0;
};

/// The fast path: 3-D DDA (Amanatides & Woo) through `semantics` (uint8 [X, Y, Z], C-order).
RayHit cast_ray(const VoxelGrid& grid, const uint8_t* semantics, int64_t free_label, const Vec3& origin,
                const Vec3& dir);
/// The obviously correct reference: every non-free voxel's box is intersected with the ray (slab method) and
/// the one entered first (along a stretch of positive length) wins. O(voxels) per ray, for tests.
RayHit cast_ray_reference(const VoxelGrid& grid, const uint8_t* semantics, int64_t free_label, const Vec3& origin,
                          const Vec3& dir);
/// A dense ray march: the voxel holding origin + (t + step/2)·dir for t = t_enter, t_enter + step, … (tests).
RayHit march_ray(const VoxelGrid& grid, const uint8_t* semantics, int64_t free_label, const Vec3& origin,
                 const Vec3& dir, double step);
/// The length of the ray's stretch inside voxel `voxel` (0 if it misses it), for tests.
double ray_chord(const VoxelGrid& grid, int64_t voxel, const Vec3& origin, const Vec3& dir);

/// The counts of one or more frames: per class, rays whose ground-truth / predicted hit is that class, and
/// per threshold and class the true positives.
struct RayCounts {
  std::vector<int64_t> gt, pred;
  std::vector<std::vector<int64_t>> tp;  ///< [threshold][class]
  int64_t rays = 0;                      ///< rays kept (ground truth hits something)
  int64_t origins = 0;                   ///< origins used, summed over frames
  RayCounts() = default;
  RayCounts(size_t num_classes, size_t num_thresholds);
  void operator+=(const RayCounts& o);
};

/// One frame: gt and pred uint8 [X, Y, Z] in training label space; fov bool [X, Y, Z] (or undefined: every
/// voxel) is consulted when p.field_of_view_only. Rays are cast in parallel; the counts are exact integers,
/// so the result does not depend on the thread count.
RayCounts ray_counts(const VoxelGrid& grid, const torch::Tensor& gt, const torch::Tensor& pred,
                     const torch::Tensor& fov, int64_t num_classes, int64_t free_label,
                     const std::vector<Vec3>& origins, const std::vector<Vec3>& directions, const RayProtocol& p);

struct RayIouScores {
  std::vector<std::vector<double>> iou;  ///< [threshold][class], NaN where a class has no ray in GT or prediction
  std::vector<double> mean;              ///< [threshold]: nanmean over the averaged classes
  double rayiou = 0.0;                   ///< mean of `mean` (NaN if none is a number)
};
RayIouScores ray_iou_scores(const RayCounts& c, const std::vector<int64_t>& averaged_classes);

/// The key of RayIoU at `threshold` metres in reports and run records: "rayiou@2" for 2 m.
std::string ray_iou_key(double threshold);

/// RayIoU over a split: add() every labelled frame, json() for the report.
class RayIouEvaluator {
 public:
  RayIouEvaluator(const Manifest& manifest, const RayIouConfig& cfg);
  /// Frame `frame_index` of `scene` (its origins come from the manifest's poses).
  void add(const std::string& scene, int64_t frame_index, const torch::Tensor& gt, const torch::Tensor& pred,
           const torch::Tensor& fov);
  const RayCounts& counts() const { return counts_; }
  int64_t frames() const { return frames_; }
  /// Replaces the counts and the frame count (the sums over the ranks of a sharded evaluation).
  void restore(RayCounts counts, int64_t frames) {
    counts_ = std::move(counts);
    frames_ = frames;
  }
  const RayProtocol& protocol() const { return protocol_; }
  int64_t rays_per_origin() const { return static_cast<int64_t>(directions_.size()); }
  /// report.json's "ray_iou": the protocol, RayIoU and RayIoU@τ, per class, and the counts.
  nlohmann::json json(const std::vector<int64_t>& averaged_classes) const;

 private:
  const Manifest& manifest_;
  VoxelGrid grid_;
  RayProtocol protocol_;
  std::vector<Vec3> directions_;
  RayCounts counts_;
  int64_t frames_ = 0;
};

}  // namespace cvtocc
