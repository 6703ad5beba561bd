#include "cvtocc/experiments/parallax.h"

#include <algorithm>
#include <cmath>

#include "cvtocc/core/error.h"
#include "cvtocc/geometry/camera.h"
#include "cvtocc/synth/camera_rig.h"
#include "cvtocc/synth/synthetic_dataset.h"

namespace cvtocc::experiments {

int finest_feature_stride(const ExperimentConfig& cfg) {
  const auto& idx = cfg.model.backbone.out_indices;
  CVTOCC_CHECK(!idx.empty(), "model.backbone.out_indices: expected at least one stage");
  return 4 << *std::min_element(idx.begin(), idx.end());
}

std::vector<ParallaxRow> parallax_budget(const ExperimentConfig& cfg, const std::string& preset,
                                         const std::vector<double>& ranges, const std::vector<double>& speeds,
                                         double fps) {
  const synth::SynthPreset rig_preset = synth::synth_preset(preset);
  std::vector<Camera> rig;
  for (const auto& c : synth::make_rig(rig_preset.rig, rig_preset.image_width, rig_preset.image_height)) rig.push_back(c.resized(cfg.data.images.scale));
  const auto& offsets = cfg.data.temporal.test_offsets;
  const int64_t oldest = offsets.empty() ? 0 : *std::max_element(offsets.begin(), offsets.end());
  const double span = static_cast<double>(oldest) / fps;
  const int stride = finest_feature_stride(cfg);
  const double voxel = cfg.grid.voxel_size[1];
  std::vector<ParallaxRow> out;
  for (double r : ranges) {
    for (double v : speeds) {
      ParallaxRow row;
      row.range_m = r;
      row.speed_mps = v;
      row.span_s = span;
      row.voxels_swept = 0.4 * r / voxel;
      const double d = v * span;  // the voxel's x in the oldest frame's ego coordinates (straight driving)
      const Vec3 p{0.0, r, 1.0};
      auto in_history = [&](double s) { return Vec3{s * p.x + d, s * p.y, s * p.z}; };
      // The camera that images the voxel nearest its image centre.
      const Camera* best = nullptr;
      double best_off = 1e300;
      for (const auto& c : rig) {
        const auto pr = project_point(c.ego2img(), in_history(1.0), static_cast<double>(c.width), static_cast<double>(c.height));
        if (!pr.in_image) continue;
        const double off = std::hypot(pr.u - 0.5 * c.width, pr.v - 0.5 * c.height);
        if (off < best_off) {
          best_off = off;
          best = &c;
        }
      }
      if (best != nullptr) {
        row.camera = best->name;
        const Mat4 m = best->ego2img();
        const int n = 41;
        PixelProjection prev;
        for (int i = 0; i < n; ++i) {
          const double s = 0.8 + 0.4 * i / (n - 1);
          const auto pr = project_point(m, in_history(s), static_cast<double>(best->width), static_cast<double>(best->height));
          if (i > 0 && pr.in_image && prev.in_image) row.pixels += std::hypot(pr.u - prev.u, pr.v - prev.v);
          prev = pr;
        }
      }
      row.feature_cells = row.pixels / stride;
      row.cells_per_voxel = row.voxels_swept > 0 ? row.feature_cells / row.voxels_swept : 0.0;
      out.push_back(row);
    }
  }
  return out;
}

}  // namespace cvtocc::experiments
