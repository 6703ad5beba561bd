// The test-time ablations of a temporal model's history (eval.history; docs/results.md, "History reliance"),
// which every network's stream step takes (occupancy_model.h).
#pragma once

#include <utility>
#include <vector>

namespace cvtocc {

/// What a temporal model is shown as its history at test time: the protocol, or an ablation of it on the same
/// weights. The single-frame model has no history: every choice is `frames`.
enum class HistoryAblation {
  Frames,    ///< the test-time protocol (spec §2.3): the history frames' BEVs and poses
  Copies,    ///< every history slot holds the current frame's BEV and pose (the zero-parallax control's input)
  Shuffled,  ///< the BEVs of another scene of the split at the same frame positions, with this scene's poses
  None,      ///< no history: every frame takes its method's first-frame rule
};
const std::vector<std::pair<const char*, HistoryAblation>>& history_ablation_names();

}  // namespace cvtocc
