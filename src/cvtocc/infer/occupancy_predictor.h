// Streaming inference: construct from a config and weights, push the frames of a stream in order, get the
// voxel labels and logits of each. The predictor owns the network's stream state (occupancy_model.h: the BEV
// history of the BEVFormer family, SOLOFusion's own), so each frame costs one pass; the previous frames' BEVs
// are cached, never recomputed. A frame of another scene resets the history (as does reset()).
//
//   cvtocc::OccupancyPredictor predictor(cfg, "work_dirs/demo/train/model.safetensors");
//   for (const auto& frame : stream) {            // PredictorFrame: images, ego2img, ego2global, scene
//     const auto out = predictor.push(frame);     // out.semantics uint8 [X, Y, Z], out.logits [X, Y, Z, C]
//   }
#pragma once

#include <algorithm>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <torch/types.h>

#include "cvtocc/config/experiment_config.h"
#include "cvtocc/data/sample_loader.h"
#include "cvtocc/models/occupancy_model.h"

namespace cvtocc {

struct PredictorFrame {
  torch::Tensor images;      ///< (N_cam, 3, H, W) float32 BGR, as the image pipeline makes them
  torch::Tensor ego2img;     ///< (N_cam, 4, 4) float64, the image resize included
  torch::Tensor ego2global;  ///< (4, 4) float64
  int64_t image_height = 0;  ///< padded H
  int64_t image_width = 0;   ///< padded W
  std::string scene;         ///< a change of scene resets the history
  torch::Tensor semantics;   ///< uint8 [X, Y, Z], the frame's labels: the history of an oracle-history model only
};

struct PredictorOutput {
  torch::Tensor semantics;     ///< uint8 [X, Y, Z], the decision: argmax of the logits minus the offsets
  torch::Tensor logits;        ///< float32 [X, Y, Z, C]
  int64_t history_frames = 0;  ///< BEVs the fusion saw (a zero BEV counts)
  double seconds = 0.0;        ///< wall time of push()
};

/// The decision: argmax over the last dimension of logits − offsets (one offset per class; empty: the plain
/// argmax), as uint8. Fast path: one fused subtract and argmax.
torch::Tensor decide_classes(const torch::Tensor& logits, const std::vector<double>& offsets);
/// The same decision voxel by voxel, class by class, in the logits' precision (float64 stays float64, others are
/// taken as float32), the first class winning a tie: the reference the tests compare against.
torch::Tensor decide_classes_reference(const torch::Tensor& logits, const std::vector<double>& offsets);

/// The current frame of a test-mode sample (T = 1).
PredictorFrame predictor_frame(const Sample& sample);

class OccupancyPredictor {
 public:
  /// Loads `weights` (a weights file or a training checkpoint) strictly into the config's network on `device`.
  OccupancyPredictor(const ExperimentConfig& cfg, const std::filesystem::path& weights,
                     const c10::Device& device = c10::kCPU);
  /// Wraps a network in memory (put in eval mode); it runs on the device its parameters are on.
  OccupancyPredictor(const ExperimentConfig& cfg, OccupancyModel net);

  void reset() {
    state_->clear();
    donor_state_->clear();
  }
  /// Per-class offsets subtracted from the logits before the argmax (decision_offsets() of the config; empty:
  /// the plain argmax). The logits of the output stay as the network gives them.
  void set_decision_offsets(std::vector<double> offsets);
  /// One frame: its images go to the network's device (the frame may be on the host), the history stays there,
  /// and the output's logits and semantics come back on the host.
  ///
  /// The history is eval.history of the config: `frames` the protocol; `copies` the current frame in every slot;
  /// `none` no history (each frame its method's first-frame rule; SOLOFusion's is copies of the frame, so for it
  /// `none` equals `copies`); `shuffled` the BEVs (SOLOFusion: BEVs and stereo features) of `donor`, a frame of
  /// another scene at the same position, streamed beside this one and posed with this scene's poses.
  PredictorOutput push(const PredictorFrame& frame, const PredictorFrame* donor = nullptr);
  /// Whether push() needs a donor frame: the ablation `shuffled` on a temporal network.
  bool needs_donor() const;
  HistoryAblation history_ablation() const { return ablation_; }
  c10::Device device() const { return net_->device(); }

  /// The network's stream state (the BEV history, SOLOFusion's history): what the next frame continues.
  const StreamState& state() const { return *state_; }
  /// The history's memory at its largest (the stream state's and, under `shuffled`, the donor's; each storage once).
  int64_t history_peak_bytes() const { return peak_bytes_; }
  OccupancyModel network() const { return net_; }

 private:
  ExperimentConfig cfg_;
  OccupancyModel net_;
  std::unique_ptr<StreamState> state_;
  std::unique_ptr<StreamState> donor_state_;  ///< `shuffled`: the donor's own state, where the network keeps one
  int64_t peak_bytes_ = 0;
  HistoryAblation ablation_ = HistoryAblation::Frames;
  std::vector<double> offsets_;
};

}  // namespace cvtocc
