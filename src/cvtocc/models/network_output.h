// What one forward pass of an occupancy network gives (the BEVFormer family's OccupancyNetwork and SOLOFusion).
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <torch/types.h>

namespace cvtocc {

struct NetworkOutput {
  torch::Tensor bev;            ///< (Q, E) the BEV before fusion (what the history caches)
  torch::Tensor fused_bev;      ///< (Q, E) after fusion
  torch::Tensor logits;         ///< (X, Y, Z, classes)
  torch::Tensor refine_logits;  ///< (X, Y, Z, 2) cost volume with history, else undefined
  int64_t history_frames = 0;   ///< BEVs the fusion saw (a zero BEV counts; 0: the fusion was bypassed)
  /// Wall seconds per stage (e.g. "backbone+neck", "encoder", "temporal_fusion", "decoder") when stage timing is
  /// on (set_stage_timing; what `cvtocc bench model` reports); empty otherwise. On CPU the stages run
  /// synchronously.
  std::vector<std::pair<std::string, double>> stage_seconds;
};

}  // namespace cvtocc
