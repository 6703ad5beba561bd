// A module's state as named tensors (parameters and buffers, the names PyTorch's state_dict uses) and strict
// loading: unknown, missing and mis-shaped tensors are all listed in one error.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>

namespace cvtocc {

using StateDict = std::vector<std::pair<std::string, torch::Tensor>>;

/// Parameters then buffers, in registration order.
StateDict state_dict(const torch::nn::Module& module);

/// Copies `tensors` into the module's parameters and buffers (converting dtype). Keys are `prefix` + the
/// module's own names; tensors whose key does not start with `prefix` are ignored. Throws an input Error
/// naming `source` and listing every unknown, missing and mis-shaped key (at most 10 of each, with counts).
void load_state_dict_strict(torch::nn::Module& module, const StateDict& tensors, const std::string& source,
                            const std::string& prefix = "");

}  // namespace cvtocc
