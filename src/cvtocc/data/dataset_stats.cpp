#include "cvtocc/data/dataset_stats.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>

#include "cvtocc/core/error.h"
#include "cvtocc/core/progress.h"
#include "cvtocc/data/image_pipeline.h"

namespace cvtocc {

std::vector<const Frame*> frames_in_time_order(const Scene& scene) {
  std::vector<const Frame*> frames;
  for (const Frame& f : scene.frames) frames.push_back(&f);
  std::stable_sort(frames.begin(), frames.end(), [](const Frame* a, const Frame* b) {
    return a->timestamp_us != b->timestamp_us ? a->timestamp_us < b->timestamp_us : a->index < b->index;
  });
  return frames;
}

double scene_speed(const Scene& scene) {
  if (scene.frames.empty()) return 0.0;
  const Vec3 d = scene.frames.back().ego2global.translation() - scene.frames.front().ego2global.translation();
  return d.norm() / static_cast<double>(scene.frames.size());
}

DatasetStats compute_dataset_stats(const Manifest& m, const std::string& split, const MaskPolicy& masks,
                                   bool read_labels, double speed_threshold, std::vector<std::string>* problems) {
  if (problems) read_labels = true;
  DatasetStats s;
  s.speed_threshold = speed_threshold;
  s.class_counts.assign(m.classes.size(), 0);
  const VoxelGrid grid(m.grid);
  double step_sum = 0;
  int64_t steps = 0;
  s.step_min = std::numeric_limits<double>::infinity();
  const auto scenes = m.scenes_of(split);
  if (problems && scenes.empty()) {
    problems->push_back((m.root / "manifest.json").string() + ": no scenes in split '" + split + "'");
  }
  ProgressBar bar(problems ? "check" : "inspect-data", read_labels ? m.num_frames(split) : 0, "frame");
  for (const Scene* scene : scenes) {
    auto& [n_scenes, n_frames] = s.splits[scene->split];
    ++n_scenes;
    n_frames += static_cast<int64_t>(scene->frames.size());
    for (size_t i = 0; i < scene->frames.size(); ++i) {
      const Frame& f = scene->frames[i];
      for (size_t c = 0; c < f.cameras.size(); ++c) {
        const auto& cam = f.cameras[c];
        ++s.image_sizes[m.cameras[c]][std::to_string(cam.width) + "x" + std::to_string(cam.height)];
        if (!problems) continue;
        try {
          const cv::Mat img = read_bgr_image(m.resolve(cam.image));
          if (img.cols != cam.width || img.rows != cam.height) {
            problems->push_back(m.resolve(cam.image).string() + ": image is " + std::to_string(img.cols) + "x" +
                                std::to_string(img.rows) + ", the manifest says " + std::to_string(cam.width) + "x" +
                                std::to_string(cam.height));
          }
        } catch (const Error& e) {
          problems->emplace_back(e.what());
        }
      }
      if (problems && f.label.empty() && scene->split != "test") {
        problems->push_back((m.root / "manifest.json").string() + ": scene " + scene->name + " frame " +
                            std::to_string(f.index) + " has no label file");
      }
      if (i > 0) {
        const double d = (f.ego2global.translation() - scene->frames[i - 1].ego2global.translation()).norm();
        s.step_min = std::min(s.step_min, d);
        s.step_max = std::max(s.step_max, d);
        step_sum += d;
        ++steps;
      }
      if (read_labels && !f.label.empty()) {
        OccupancyLabels l;
        try {
          l = read_occ_labels(m.resolve(f.label), m.label_format, grid.dims(), static_cast<int64_t>(m.classes.size()),
                              masks);
        } catch (const Error& e) {
          if (!problems) throw;
          problems->emplace_back(e.what());
          bar.advance();
          continue;
        }
        ++s.labelled_frames;
        s.voxels += l.semantics.numel();
        s.valid += l.valid.sum().item<int64_t>();
        s.camera += l.camera.sum().item<int64_t>();
        s.lidar += l.lidar.sum().item<int64_t>();
        s.infov += l.infov.sum().item<int64_t>();
        const auto counts =
            torch::bincount(l.semantics.masked_select(l.valid).to(torch::kInt64), {}, static_cast<int64_t>(m.classes.size()));
        const auto* p = counts.data_ptr<int64_t>();
        for (size_t c = 0; c < m.classes.size(); ++c) s.class_counts[c] += p[c];
      }
      if (read_labels) bar.advance();
    }
    const double v = scene_speed(*scene);
    s.scene_speeds.emplace_back(scene->name, v);
    (v > speed_threshold ? s.fast_scenes : s.slow_scenes)++;
  }
  bar.finish();
  if (steps == 0) s.step_min = 0;
  s.step_mean = steps ? step_sum / static_cast<double>(steps) : 0.0;
  return s;
}

std::string format_dataset_stats(const Manifest& m, const DatasetStats& s, const MaskPolicy& masks) {
  std::ostringstream out;
  out << std::fixed << std::setprecision(3);
  const VoxelGrid grid(m.grid);
  out << "dataset: " << m.dataset << " (" << label_format_name(m.label_format) << ", manifest v" << m.version
      << ") at " << m.root.string() << "\n";
  out << "grid: " << grid.size_x() << " x " << grid.size_y() << " x " << grid.size_z() << " voxels of "
      << m.grid.voxel_size[0] << " x " << m.grid.voxel_size[1] << " x " << m.grid.voxel_size[2] << " m\n";
  for (const auto& [split, counts] : s.splits) {
    out << "split " << split << ": " << counts.first << " scenes, " << counts.second << " frames\n";
  }
  out << "cameras (" << m.cameras.size() << "):\n";
  for (const auto& cam : m.cameras) {
    out << "  " << cam << ":";
    auto it = s.image_sizes.find(cam);
    if (it != s.image_sizes.end()) {
      for (const auto& [size, n] : it->second) out << " " << size << " (" << n << " frames)";
    }
    out << "\n";
  }
  out << "ego motion: step between frames min " << s.step_min << " / mean " << s.step_mean << " / max "
      << s.step_max << " m; scene speed (net displacement / frames, spec 5.3): " << s.fast_scenes
      << " fast and " << s.slow_scenes << " slow at " << s.speed_threshold << " m/frame\n";
  if (s.labelled_frames > 0) {
    auto pct = [&](int64_t n) { return 100.0 * static_cast<double>(n) / static_cast<double>(std::max<int64_t>(s.voxels, 1)); };
    out << "labels: " << s.labelled_frames << " frames; valid voxels (" << masks.describe(m.label_format)
        << ") " << std::setprecision(1) << pct(s.valid) << " %, camera " << pct(s.camera) << " %, lidar "
        << pct(s.lidar) << " %, infov " << pct(s.infov) << " %\n";
    out << "class histogram over valid voxels:\n";
    for (size_t c = 0; c < m.classes.size(); ++c) {
      const double share = s.valid ? 100.0 * static_cast<double>(s.class_counts[c]) / static_cast<double>(s.valid) : 0.0;
      out << "  " << std::setw(2) << c << " " << std::left << std::setw(20) << m.classes[c] << std::right
          << std::setw(12) << s.class_counts[c] << "  " << std::setw(6) << std::setprecision(2) << share << " %\n";
    }
  } else {
    out << "labels: not read\n";
  }
  return out.str();
}

std::vector<std::string> check_dataset_files(const Manifest& m, const std::string& split, const MaskPolicy& masks) {
  std::vector<std::string> problems;
  compute_dataset_stats(m, split, masks, true, 1.0, &problems);
  return problems;
}

}  // namespace cvtocc
