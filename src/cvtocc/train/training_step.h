// One training step (spec §4): the history pass without gradient, the forward pass and losses, backward, and the
// guarded AdamW update. The training loop and `cvtocc bench train` run this same function.
#pragma once

#include <chrono>
#include <map>
#include <string>

#include "cvtocc/data/sample_loader.h"
#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/models/occupancy_network.h"
#include "cvtocc/train/adamw.h"

namespace cvtocc {

/// Where a step's wall time went (seconds).
struct StepSplit {
  double history = 0;    ///< BEVs of the history frames (no gradient)
  double forward = 0;    ///< the current frame's forward pass and the losses
  double backward = 0;
  double optimizer = 0;  ///< clipping and the AdamW update
};

struct StepOutcome {
  double loss = 0;                      ///< the total, before the update
  std::map<std::string, double> terms;  ///< each loss term
  StepResult update;                    ///< applied or skipped (non-finite), and the gradient norm
  int64_t history_frames = 0;           ///< BEVs the fusion saw (0: fusion bypassed)
  StepSplit seconds;
  c10::Device device{c10::kCPU};        ///< where the step ran (the network's device)
};

/// Seconds of wall time since `t` (the trainer's and the step's one clock).
double seconds_since(std::chrono::steady_clock::time_point t);

/// Runs one step on `sample` at learning rate `lr`, leaving the network in train mode. The sample may be on the
/// host: its images and labels go to the network's device for the step (poses stay on the host, core/device.h).
StepOutcome training_step(OccupancyNetworkImpl& net, AdamW& optimizer, const OccupancyLossConfig& loss_cfg,
                          const Sample& sample, double lr, double grad_clip);

}  // namespace cvtocc
