// Streams the frames of a dataset split (or one scene) through an OccupancyPredictor in scene and frame order,
// the test-time protocol of spec §2.3, and hands each frame's sample and output to a callback. `cvtocc infer`
// writes prediction files from it, `cvtocc eval` scores it.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <c10/core/Device.h>

#include "cvtocc/config/experiment_config.h"
#include "cvtocc/infer/occupancy_predictor.h"

namespace cvtocc {

struct StreamStats {
  int64_t frames = 0;
  double mean_seconds = 0.0, median_seconds = 0.0, max_seconds = 0.0;  ///< per push()
  double total_seconds = 0.0;
  int64_t peak_rss_bytes = 0;
  int64_t history_peak_bytes = 0;  ///< the history at its largest (the BEV cache, or SOLOFusion's stream)
  std::vector<std::string> donors;  ///< eval.history=shuffled: the scene each frame's history came from
};

/// The ablation `shuffled`'s donor for frame idx of a split: the frame at the same position (the last, where it
/// is shorter) of the next scene of the split (the first after the last), never a frame of the same scene.
int64_t donor_frame_index(const SplitIndex& index, int64_t idx);

using FrameCallback = std::function<void(const Sample& sample, const PredictorOutput& out)>;

/// Which scenes of a split one rank streams: those whose position in the split's scene list is `index` modulo
/// `count` (the history never crosses a scene, so a split sharded by scene streams as a whole one does).
struct SceneShard {
  int index = 0;
  int count = 1;
};

/// scene: "" = every scene of `split` (of `shard`). An unknown scene is a usage Error listing the split's scenes.
/// A shard with no scene streams nothing.
StreamStats stream_split(const ExperimentConfig& cfg, const std::shared_ptr<const Manifest>& manifest,
                         const std::string& split, const std::string& scene, OccupancyPredictor& predictor,
                         const FrameCallback& on_frame, bool progress_bar = true, SceneShard shard = {});

struct InferOptions {
  std::filesystem::path data, weights, out;
  std::string split = "val";
  std::string scene;  ///< "" = all scenes of the split
  c10::Device device{c10::kCPU};  ///< where the network runs
};

/// cvtocc infer: prediction files out/<scene>/<frame>.npz, out/latency.jsonl (one line per frame: scene, frame,
/// seconds, history frames, peak memory) and out/summary.json. Returns the stream statistics.
StreamStats run_inference(const ExperimentConfig& cfg, const InferOptions& opts);

}  // namespace cvtocc
