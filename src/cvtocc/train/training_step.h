// One training step (spec §4): for each of the step's samples the history pass without gradient, the forward
// pass and losses, and the backward; then the gradients summed over the ranks (data parallelism) and the guarded
// AdamW update. The training loop and `cvtocc bench train` run this same function.
#pragma once

#include <chrono>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "cvtocc/core/precision.h"
#include "cvtocc/core/prefetch.h"
#include "cvtocc/data/sample_loader.h"
#include "cvtocc/distributed/data_parallel.h"
#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/models/occupancy_model.h"
#include "cvtocc/train/adamw.h"

namespace cvtocc {

/// Where a step's wall time went (seconds).
struct StepSplit {
  double history = 0;        ///< BEVs of the history frames (no gradient)
  double forward = 0;        ///< the current frame's forward pass and the losses
  double backward = 0;
  double communication = 0;  ///< the losses and gradients summed over the ranks (0 in one process)
  double optimizer = 0;      ///< clipping and the AdamW update
};

struct StepOutcome {
  double loss = 0;                      ///< the total, before the update: the mean over the step's samples (all ranks)
  std::map<std::string, double> terms;  ///< each loss term, likewise
  StepResult update;                    ///< applied or skipped (non-finite), and the gradient norm
  int64_t history_frames = 0;           ///< BEVs the fusion saw for this rank's first sample (0: fusion bypassed)
  StepSplit seconds;
  c10::Device device{c10::kCPU};        ///< where the step ran (the network's device)
};

/// Seconds of wall time since `t` (the trainer's and the step's one clock).
double seconds_since(std::chrono::steady_clock::time_point t);

/// The positions of an epoch's shuffled order that one rank trains on in steps [first_step, steps), per_rank
/// samples a rank and step: step k's batch is the positions [k·B, (k + 1)·B), B = per_rank · ranks, and rank r
/// takes the per_rank of them from k·B + r·per_rank, so that the global order does not depend on the ranks.
std::vector<int64_t> rank_epoch_positions(int64_t first_step, int64_t steps, int64_t per_rank, int rank, int ranks);

/// The samples one rank takes in steps [first_step, steps) of epoch `epoch` (rank_epoch_positions of the loader's
/// epoch order), loaded ahead by the loader's workers in that order. The trainer and `bench train` read their
/// samples through it.
std::unique_ptr<OrderedPrefetcher<Sample>> rank_epoch_samples(const SampleLoader& loader, int64_t epoch,
                                                             int64_t first_step, int64_t steps, int64_t per_rank,
                                                             int rank, int ranks);

/// How a step's gradients are combined: over `global_samples` samples in all (this rank's and the others'),
/// summed over the ranks by `gradients` through `comm`. The default is one process, one sample.
struct StepSync {
  Communicator* comm = nullptr;
  GradientAllReduce* gradients = nullptr;
  int64_t global_samples = 1;
  /// A network that trains by streaming (OccupancyModelImpl::trains_by_streaming, SOLOFusion): the states of its
  /// streams (data.temporal.streams), one per stream; a sample reads the one of its stream (Sample::stream; when
  /// the sample continues it: the same scene, the next frame; otherwise the scene starts afresh) and advances it.
  /// Required for such a network; ignored otherwise.
  std::vector<StreamState*> streams;
};

/// Runs one step on this rank's `samples` at learning rate `lr`, leaving the network in train mode. Each
/// sample's loss enters the gradient with weight 1 / global_samples (the step's loss is their mean). The samples
/// may be on the host: their images and labels go to the network's device (poses stay on the host,
/// core/device.h). A non-finite loss on any sample of any rank skips the update on every rank.
/// `precision`: the forward passes (history and current frame) in float32 or under bfloat16 autocast
/// (core/precision.h); the losses, the backward's gradients and the update are float32 either way.
StepOutcome training_step(OccupancyModelImpl& net, AdamW& optimizer, const OccupancyLossConfig& loss_cfg,
                          const std::vector<const Sample*>& samples, double lr, double grad_clip,
                          const StepSync& sync = {}, TrainingPrecision precision = TrainingPrecision::Float32);
/// Step `step_index` (0-based) of a run with seed `seed` on this rank, as the trainer takes it: with more than one
/// rank each rank first draws its own dropout stream, a function of (seed, step, rank) so that a resumed rank
/// draws as it would have, and takes rank 0's BatchNorm statistics (as DistributedDataParallel keeps them); then
/// training_step. In one process it is training_step.
StepOutcome rank_training_step(OccupancyModelImpl& net, AdamW& optimizer, const OccupancyLossConfig& loss_cfg,
                               const std::vector<const Sample*>& samples, double lr, double grad_clip,
                               const StepSync& sync, uint64_t seed, int64_t step_index,
                               TrainingPrecision precision = TrainingPrecision::Float32);

/// One sample, one process.
StepOutcome training_step(OccupancyModelImpl& net, AdamW& optimizer, const OccupancyLossConfig& loss_cfg,
                          const Sample& sample, double lr, double grad_clip);

}  // namespace cvtocc
