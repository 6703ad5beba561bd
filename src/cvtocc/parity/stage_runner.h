// The parity harness behind `cvtocc run-module`: one stage of the network on named input tensors, with
// weights keyed by the stage's own parameter names, returning named outputs (and gradients). Stages,
// tensor names and layouts are documented in docs/parity.md.
#pragma once

#include <string>
#include <vector>

#include <c10/core/Device.h>

#include "cvtocc/config/experiment_config.h"
#include "cvtocc/data/npy.h"

namespace cvtocc {

/// backbone, neck, encoder, temporal_fusion, decoder, head, loss, model; SOLOFusion's view_transformer,
/// stereo_depth, bev_fusion (its backbone, neck, head, loss and model are its own: docs/parity.md)
const std::vector<std::string>& stage_names();

struct StageRunOptions {
  bool train = false;  ///< train mode (dropout, batch statistics) instead of eval mode
  bool grad = false;   ///< also the gradients of Σ outputs w.r.t. the float inputs and the parameters
  c10::Device device{c10::kCPU};  ///< where the stage runs: its float inputs and parameters go there, the
                                  ///< poses stay on the host; the outputs are written from host copies
};

/// Runs `stage`. weights: the stage's own names (may be empty: the config's initialisation, seeded by the
/// caller); unknown, missing or mis-shaped weights are an input Error naming `weights_source`. Missing or
/// mis-shaped inputs are an input Error naming `inputs_source`.
/// Outputs: the stage's tensors, then with grad "grad.input.<name>" and "grad.param.<name>".
NamedTensors run_stage(const ExperimentConfig& cfg, const std::string& stage, const NamedTensors& inputs,
                       const std::string& inputs_source, const NamedTensors& weights,
                       const std::string& weights_source, const StageRunOptions& opts);

}  // namespace cvtocc
