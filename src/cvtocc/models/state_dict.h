// A module's state as named tensors (parameters and buffers, the names PyTorch's state_dict uses) and strict
// loading: unknown, missing and mis-shaped tensors are all listed in one error.
#pragma once

#include <functional>
#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>

namespace cvtocc {

using StateDict = std::vector<std::pair<std::string, torch::Tensor>>;

/// Parameters then buffers, in registration order.
StateDict state_dict(const torch::nn::Module& module);

/// Which of a module's tensors a strict load covers, and how the file names them.
struct StrictLoadScope {
  /// Only module keys starting with this take part; the file names them without it.
  std::string prefix;
  /// Further restricts the module keys (full names) that take part; empty = all under `prefix`.
  std::function<bool(const std::string&)> include;
  /// What the weights are for, in the error ("the model", "stage 'decoder'").
  std::string what = "the model";
};

/// Copies `tensors` into the scope's parameters and buffers (moving them to the module's device). Every tensor
/// of the file must match one in the scope and vice versa, with equal shapes and dtypes (a float16 or float64
/// file is not cast into a float32 model without a word); otherwise throws an input Error naming `source` and
/// listing every unknown, missing, mis-shaped and mis-typed name (at most 10 of each, with counts).
void load_state_dict_strict(torch::nn::Module& module, const StateDict& tensors, const std::string& source,
                            const StrictLoadScope& scope = {});

}  // namespace cvtocc
