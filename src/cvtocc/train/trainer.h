// The training loop (spec §2.1, §2.2, §4): temporal queues from the data layer, history BEVs without gradient,
// the occupancy and refine losses, AdamW with the backbone group, clipping, warmup + cosine, checkpoints that
// resume to the same losses, skipped non-finite steps, a progress bar and a JSONL log.
//
// Work folder:
//   config.yaml                      the resolved config
//   train.jsonl                      one line per step: step, epoch, lr, every loss term, grad norm, time (and its
//                                    split: data wait, history pass, forward + loss, backward, optimizer), memory
//   checkpoints/latest.safetensors   the newest checkpoint (every train.checkpoint_interval steps and epoch end)
//   checkpoints/epoch_NNN.safetensors
//   model.safetensors                the final weights (official names only)
#pragma once

#include <csignal>

#include <filesystem>
#include <string>

#include <c10/core/Device.h>

#include "cvtocc/config/experiment_config.h"

namespace cvtocc {

class Communicator;

struct TrainOptions {
  std::filesystem::path data;       ///< dataset folder
  std::filesystem::path work_dir;   ///< outputs (created)
  bool resume = false;              ///< continue from work_dir/checkpoints/latest.safetensors
  bool overwrite = false;           ///< a fresh run may replace an earlier run's weights and log in work_dir
  uint64_t seed = 0;                ///< model initialisation, data order and queue draws
  c10::Device device{c10::kCPU};    ///< where the network, its optimizer state and each step's batch live
  /// One rank of a data-parallel group (null: one process). Rank 0 writes the work folder; every rank reads it.
  Communicator* comm = nullptr;
  int abort_rank = 0;               ///< testing: the rank that abort_after_step kills
  int64_t abort_after_step = 0;     ///< testing: kill the process (SIGKILL) right after this step, as a crash would
  int abort_signal = SIGKILL;       ///< testing: the signal abort_after_step raises (SIGTERM: a preemption)
  bool progress_bar = true;
};

struct TrainSummary {
  int64_t steps = 0;            ///< total steps taken, earlier runs included
  int64_t steps_this_run = 0;
  int64_t skipped_steps = 0;
  double seconds = 0.0;         ///< this run
  double last_loss = 0.0;
  int64_t peak_rss_bytes = 0;
  std::filesystem::path weights;  ///< work_dir/model.safetensors
};

TrainSummary train_model(const ExperimentConfig& cfg, const TrainOptions& opts);

/// Paths inside a work folder.
std::filesystem::path latest_checkpoint_path(const std::filesystem::path& work_dir);
std::filesystem::path final_weights_path(const std::filesystem::path& work_dir);
std::filesystem::path train_log_path(const std::filesystem::path& work_dir);

}  // namespace cvtocc
