// Training checkpoints: one .safetensors file, written atomically. The model's tensors carry their official
// names (so a checkpoint is also a weights file that `eval`, `infer` and the Python tools read); the training
// state lives under names with a '/' — optimizer/… (AdamW moments and steps), rng/torch (the global CPU
// generator) and, for a run on CUDA, rng/cuda (that device's generator) — and in the metadata: format, version, progress (step, epoch, position in the epoch's order,
// skipped steps), the resolved config and the cvtocc version.
#pragma once

#include <filesystem>
#include <string>

#include <torch/types.h>

#include "cvtocc/data/npy.h"
#include "cvtocc/data/safetensors.h"  // load_model_weights: the model tensors of a checkpoint
#include "cvtocc/models/solofusion_network.h"
#include "cvtocc/models/state_dict.h"

namespace cvtocc {

inline constexpr const char* kCheckpointFormat = "cvtocc-checkpoint";
inline constexpr int kCheckpointVersion = 1;

struct TrainingProgress {
  int64_t step = 0;             ///< optimizer steps taken (skipped steps included)
  int64_t epoch = 0;            ///< the epoch to continue
  int64_t epoch_position = 0;   ///< the next position in that epoch's visiting order
  int64_t nonfinite_steps = 0;  ///< steps skipped so far for a non-finite loss or gradient
  uint64_t seed = 0;            ///< the run's seed: with the epoch it fixes the visiting order and queue draws
  int64_t batch = 1;            ///< samples per step, all ranks together (steps are counted in these)
};

struct Checkpoint {
  StateDict model;
  NamedTensors optimizer;
  torch::Tensor torch_rng;  ///< uint8 state of the default CPU generator
  torch::Tensor cuda_rng;   ///< uint8 state of the training device's default CUDA generator (rng/cuda); undefined on CPU
  TrainingProgress progress;
  /// A streaming network's histories (SOLOFusion), one per stream (data.temporal.streams), at the step, under
  /// streams/<k>/… (the scene and frame of each in the progress), so that a resumed run continues each stream's
  /// scene exactly; empty for the others. Older checkpoints' stream/… are read as stream 0.
  std::vector<SoloFusionHistory> streams;
  std::string config_yaml;
  std::string cvtocc_version;
  std::string cvtocc_commit;  ///< `git describe` of the cvtocc that wrote it; empty in checkpoints before 2026-12-24
};

void save_checkpoint(const std::filesystem::path& path, const Checkpoint& ckpt);
/// Throws an input Error naming the file if it is not a readable cvtocc checkpoint.
Checkpoint load_checkpoint(const std::filesystem::path& path);

/// The resolved config stored in a checkpoint ("" for a plain weights file).
std::string checkpoint_config_yaml(const std::filesystem::path& path);

}  // namespace cvtocc
