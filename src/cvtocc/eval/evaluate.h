// `cvtocc eval`: score a model by streaming each scene of the split in order with the test-time history
// protocol (spec §2.3), or score a folder of prediction files from any method; write report.json and report.md.
#pragma once

#include <filesystem>
#include <string>

#include <c10/core/Device.h>
#include <vector>

#include <nlohmann/json.hpp>

#include "cvtocc/config/experiment_config.h"

namespace cvtocc {

class Communicator;

struct EvalOptions {
  std::filesystem::path data;      ///< dataset folder
  std::filesystem::path out;       ///< report folder
  std::filesystem::path weights;   ///< model mode: weights or checkpoint
  std::filesystem::path pred_dir;  ///< prediction-files mode
  std::string config_file;         ///< recorded in the report
  std::string method;              ///< a name for the report ("" = "model" / "prediction files")
  bool save_predictions = false;   ///< model mode: also write out/predictions/<scene>/<frame>.npz
  /// Model mode, a diagnostic: also score the decision at each of these eval.logit_adjustment values τ (the
  /// report's "decision_sweep": mIoU, binary IoUs and the confusion matrix per τ), in the same streaming pass.
  /// Reading τ off val is tuning on the test split: the sweep shows what the decision costs, it picks nothing.
  std::vector<double> decision_sweep;
  bool progress_bar = true;
  c10::Device device{c10::kCPU};   ///< model mode: where the network runs (the metrics are computed on the host)
  /// Model mode, one rank of a group (null: one process): each rank streams the scenes of its shard
  /// (SceneShard: scene i on rank i mod ranks), the counts are summed over the ranks, and rank 0 writes the
  /// report (the same report as one process gives) and gathers the prediction files. Prediction-files mode
  /// runs on rank 0 alone.
  Communicator* comm = nullptr;
};

/// Runs the evaluation, writes the report files and returns the report. Exactly one of weights and pred_dir.
nlohmann::json evaluate(const ExperimentConfig& cfg, const EvalOptions& opts);

}  // namespace cvtocc
