#include "cvtocc/infer/stream_runner.h"

#include <algorithm>
#include <fstream>
#include <map>
#include <optional>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/device.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/progress.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/infer/prediction_files.h"

namespace cvtocc {

int64_t donor_frame_index(const SplitIndex& index, int64_t idx) {
  const int64_t n = index.num_scenes();
  CVTOCC_INTERNAL_CHECK(n >= 2, "donor_frame_index: a split of ", n, " scenes");
  const int64_t s = (index.scene_ordinal(idx) + 1) % n;
  const int64_t length = static_cast<int64_t>(index.scene(index.scene_start(s)).frames.size());
  return index.scene_start(s) + std::min(index.position(idx), length - 1);
}

StreamStats stream_split(const ExperimentConfig& cfg, const std::shared_ptr<const Manifest>& manifest,
                         const std::string& split, const std::string& scene, OccupancyPredictor& predictor,
                         const FrameCallback& on_frame, bool progress_bar, SceneShard shard) {
  validate_against_dataset(cfg, *manifest);
  SampleLoader loader(manifest, split, cfg.data, SampleMode::Test, 0);
  std::map<std::string, int> ordinal;
  for (const Scene* s : loader.index().scenes()) ordinal.emplace(s->name, static_cast<int>(ordinal.size()));
  std::vector<int64_t> indices;
  for (int64_t i = 0; i < loader.size(); ++i) {
    const auto& name = loader.index().scene(i).name;
    if ((scene.empty() || name == scene) && ordinal.at(name) % shard.count == shard.index) indices.push_back(i);
  }
  if (!scene.empty() && indices.empty()) {
    std::string names;
    for (const Scene* s : loader.index().scenes()) names += (names.empty() ? "" : ", ") + s->name;
    throw usage_error("--scene: no scene '", scene, "' in split '", split, "' (scenes: ", names, ")");
  }
  if (indices.empty() && shard.count > 1) return StreamStats{};  // more ranks than scenes: this one has none
  if (indices.empty()) throw input_error(manifest->root.string(), ": split '", split, "' has no frames");
  const bool shuffled = predictor.needs_donor();
  if (shuffled && loader.index().num_scenes() < 2) {
    throw usage_error("eval.history=shuffled: split '", split, "' of ", manifest->root.string(), " has ",
                      loader.index().num_scenes(), " scene; the ablation takes the history from another scene");
  }
  predictor.reset();
  StreamStats stats;
  std::vector<double> times;
  ProgressBar bar("stream", static_cast<int64_t>(indices.size()), "frame", progress_bar ? nullptr : stderr);
  const auto start = std::chrono::steady_clock::now();
  auto run = [&](const Sample& sample) {
    std::optional<PredictorFrame> donor;
    if (shuffled) {
      const int64_t idx = sample.indices.back();
      const int64_t d = donor_frame_index(loader.index(), idx);
      donor = predictor_frame(loader.load(d));
      stats.donors.emplace_back(loader.index().scene(d).name);
    }
    const auto out = predictor.push(predictor_frame(sample), donor ? &*donor : nullptr);
    times.push_back(out.seconds);
    on_frame(sample, out);
    bar.advance();
  };
  if (scene.empty() && shard.count == 1) {
    auto epoch = loader.epoch(0);  // test mode: 0..n-1 in order, prefetched
    while (auto s = epoch.next()) run(*s);
  } else {
    for (int64_t i : indices) run(loader.load(i));
  }
  bar.finish();
  stats.frames = static_cast<int64_t>(times.size());
  stats.total_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  double sum = 0;
  for (double t : times) sum += t;
  stats.mean_seconds = sum / static_cast<double>(times.size());
  auto sorted = times;
  std::sort(sorted.begin(), sorted.end());
  stats.median_seconds = sorted[sorted.size() / 2];
  stats.max_seconds = sorted.back();
  stats.peak_rss_bytes = peak_rss_bytes();
  stats.history_peak_bytes = predictor.history_peak_bytes();
  return stats;
}

StreamStats run_inference(const ExperimentConfig& cfg, const InferOptions& opts) {
  const auto manifest = std::make_shared<const Manifest>(load_manifest(opts.data));
  OccupancyPredictor predictor(cfg, opts.weights, opts.device);
  const auto offsets = decision_offsets(cfg, *manifest);
  predictor.set_decision_offsets(offsets);
  // All or nothing: the files go to a partial folder that is moved into opts.out once the stream has finished.
  StagedFolder staged(opts.out);
  std::string latency;
  const auto stats = stream_split(cfg, manifest, opts.split, opts.scene, predictor,
                                  [&](const Sample& s, const PredictorOutput& out) {
                                    const auto& scene = s.scenes.back();
                                    const int64_t frame = s.frame_indices.back();
                                    write_prediction(prediction_path(staged.path(), scene, frame), out.semantics);
                                    latency += nlohmann::json{{"scene", scene},
                                                              {"frame", frame},
                                                              {"seconds", out.seconds},
                                                              {"history_frames", out.history_frames},
                                                              {"peak_rss_mib", peak_rss_bytes() / double(1 << 20)}}
                                                   .dump() +
                                               "\n";
                                  });
  write_text_atomically(staged.path() / "latency.jsonl", latency);
  const nlohmann::json summary = {{"frames", stats.frames},
                                  {"seconds_per_frame", {{"mean", stats.mean_seconds},
                                                         {"median", stats.median_seconds},
                                                         {"max", stats.max_seconds}}},
                                  {"peak_rss_mib", stats.peak_rss_bytes / double(1 << 20)},
                                  {"history_peak_mib", stats.history_peak_bytes / double(1 << 20)},
                                  {"threads", build_info().threads},
                                  {"device", device_name(opts.device)},
                                  {"weights", opts.weights.string()},
                                  {"dataset", opts.data.string()},
                                  {"split", opts.split},
                                  {"scene", opts.scene},
                                  {"decision", {{"logit_adjustment", cfg.eval.logit_adjustment}, {"offsets", offsets}}}};
  write_text_atomically(staged.path() / "summary.json", summary.dump(2) + "\n");
  staged.commit();
  return stats;
}

}  // namespace cvtocc
