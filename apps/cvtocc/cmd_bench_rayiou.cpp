// cvtocc bench rayiou: frames per second of RayIoU (eval/ray_iou.h) over a split held in memory.
#include <chrono>
#include <cstdio>
#include <iostream>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "cli_common.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/data/occ_labels.h"
#include "cvtocc/eval/occupancy_metrics.h"
#include "cvtocc/eval/ray_iou.h"
#include "cvtocc/infer/prediction_files.h"

namespace cvtocc::cli {

void add_bench_rayiou_command(CLI::App* bench, const GlobalOptions& /*globals*/) {
  struct Options {
    ConfigOptions config;
    std::string data, split = "val", pred_dir, json;
    int64_t frames = 0;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = bench->add_subcommand(
      "rayiou", "frames/s of RayIoU over a split's label files held in memory (reading them is not timed)");
  opts->config.add_to(cmd, false);
  cmd->add_option("-d,--data", opts->data, "dataset folder (manifest.json)")->required();
  cmd->add_option("--split", opts->split, "split to score; default: val");
  cmd->add_option("--frames", opts->frames, "score at most this many labelled frames; default: 0 = all")
      ->check(non_negative());
  cmd->add_option("-p,--pred-dir", opts->pred_dir,
                  "score PRED_DIR/<scene>/<frame>.npz; default: each frame's ground truth shifted one voxel along "
                  "x (neither perfect nor empty, so every ray is cast twice)");
  cmd->add_option("--json", opts->json, "also write the figures as JSON to this file; default: none");
  cmd->callback([opts]() {
    const ExperimentConfig cfg = opts->config.resolve();
    const Manifest manifest = load_manifest(opts->data);
    const VoxelGrid grid(manifest.grid);
    const auto C = static_cast<int64_t>(manifest.classes.size());
    struct Item {
      std::string scene;
      int64_t frame;
      torch::Tensor gt, pred, fov;
    };
    std::vector<Item> items;
    for (const Scene* s : manifest.scenes_of(opts->split)) {
      for (const Frame& f : s->frames) {
        if (f.label.empty() || (opts->frames > 0 && static_cast<int64_t>(items.size()) >= opts->frames)) continue;
        auto labels = read_occ_labels(manifest.resolve(f.label), manifest.label_format, grid.dims(), C, cfg.data.masks);
        torch::Tensor pred = opts->pred_dir.empty()
                                 ? torch::roll(labels.semantics, {1}, {0})
                                 : read_prediction(prediction_path(opts->pred_dir, s->name, f.index), grid.dims(), C);
        items.push_back({s->name, f.index, labels.semantics, pred, labels.infov});
      }
    }
    if (items.empty()) {
      throw input_error(opts->data, ": split '", opts->split, "' has no labelled frames to score");
    }
    RayIouEvaluator rays(manifest, cfg.eval.ray_iou);
    const auto t0 = std::chrono::steady_clock::now();
    for (const auto& it : items) rays.add(it.scene, it.frame, it.gt, it.pred, it.fov);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const auto& c = rays.counts();
    // Every origin's rays are cast through the ground truth; the kept ones also through the prediction.
    const int64_t casts = c.origins * rays.rays_per_origin() + c.rays;
    const double fps = static_cast<double>(items.size()) / seconds;
    const auto j_scores = rays.json(headline_classes(manifest.label_format, C, manifest.free_label));
    const BuildInfo info = build_info();
    char line[512];
    std::snprintf(line, sizeof(line),
                  "bench rayiou: %zu frames of %s (grid %lld x %lld x %lld) in %.3f s = %.1f frames/s; %.1f origins "
                  "per frame, %lld rays per origin, %.2f M casts/s; RayIoU %.2f; %d threads\n",
                  items.size(), opts->split.c_str(), static_cast<long long>(grid.size_x()),
                  static_cast<long long>(grid.size_y()), static_cast<long long>(grid.size_z()), seconds, fps,
                  static_cast<double>(c.origins) / static_cast<double>(items.size()),
                  static_cast<long long>(rays.rays_per_origin()), static_cast<double>(casts) / seconds / 1e6,
                  j_scores["rayiou"].is_number() ? 100.0 * j_scores["rayiou"].get<double>() : 0.0, info.threads);
    std::cout << line;
    if (!opts->json.empty()) {
      nlohmann::json j = {{"bench", "rayiou"},
                          {"dataset", opts->data},
                          {"split", opts->split},
                          {"frames", items.size()},
                          {"grid", grid.dims()},
                          {"seconds", seconds},
                          {"frames_per_second", fps},
                          {"casts_per_second", static_cast<double>(casts) / seconds},
                          {"prediction", opts->pred_dir.empty() ? "ground truth shifted one voxel along x" : opts->pred_dir},
                          {"ray_iou", j_scores},
                          {"threads", info.threads},
                          {"cvtocc", info.version + " " + info.commit}};
      write_text_atomically(opts->json, j.dump(1) + "\n");
    }
  });
}

}  // namespace cvtocc::cli
