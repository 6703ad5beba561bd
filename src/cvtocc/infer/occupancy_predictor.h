// Streaming inference: construct from a config and weights, push the frames of a stream in order, get the
// voxel labels and logits of each. The predictor owns the BEV history (models/bev_history.h), so each frame
// costs one backbone + encoder pass; the previous frames' BEVs are cached, never recomputed. A frame of
// another scene resets the history (as does reset()).
//
//   cvtocc::OccupancyPredictor predictor(cfg, "work_dirs/demo/train/model.safetensors");
//   for (const auto& frame : stream) {            // PredictorFrame: images, ego2img, ego2global, scene
//     const auto out = predictor.push(frame);     // out.semantics uint8 [X, Y, Z], out.logits [X, Y, Z, C]
//   }
#pragma once

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include <torch/types.h>

#include "cvtocc/config/experiment_config.h"
#include "cvtocc/data/sample_loader.h"
#include "cvtocc/models/bev_history.h"
#include "cvtocc/models/occupancy_network.h"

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
  OccupancyPredictor(const ExperimentConfig& cfg, OccupancyNetwork net);

  void reset() {
    history_.reset();
    stream_.clear();
    donor_stream_.clear();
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

  const BevHistory& history() const { return history_; }
  /// The history's memory at its largest: the BEV history's, or a streaming network's state (each storage once).
  int64_t history_peak_bytes() const { return std::max(history_.peak_bytes(), stream_peak_bytes_); }
  /// A streaming network's (SOLOFusion's) history, which it keeps instead of the BEV history.
  const SoloFusionHistory& stream() const { return stream_; }
  OccupancyNetwork network() const { return net_; }

 private:
  ExperimentConfig cfg_;
  OccupancyNetwork net_;
  BevHistory history_;
  SoloFusionHistory stream_;
  SoloFusionHistory donor_stream_;  ///< `shuffled` on SOLOFusion: the donor scene's own stream
  int64_t stream_peak_bytes_ = 0;
  HistoryAblation ablation_ = HistoryAblation::Frames;
  std::vector<double> offsets_;
};

}  // namespace cvtocc
