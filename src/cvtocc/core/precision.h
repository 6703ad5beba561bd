// Reduced precision in training (issue 34, docs/performance.md §6): an option measured on its own, never a default.
//
// `train.precision: bfloat16` runs the training step's forward passes (the history pass and the current frame's)
// under LibTorch's autocast in bfloat16: matrix products and convolutions take bfloat16 inputs and give bfloat16
// outputs (autocast's lower-precision list); other ops run as autocast's lists for the LibTorch version say (in
// 1.13 most, BatchNorm among them, in the type of their inputs; the lists differ between versions, so how far
// bfloat16 spreads does too). The parameters, the gradients, the optimizer and the losses stay float32. The
// network keeps float32 islands where bfloat16 would cost accuracy or where an op has no bfloat16 kernel: the
// losses, the custom ops (sampling, deformable attention and convolution, stereo correlation, voxel pooling, the
// shifted sum), LayerNorm, the attention's sampling offsets and softmax (Float32Island and float32_input below).
// On a CPU without native bfloat16 (AVX512-BF16 or AMX) the products are emulated and slower than float32.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <c10/core/DispatchKeySet.h>
#include <c10/core/impl/LocalDispatchKeySet.h>
#include <torch/types.h>

namespace cvtocc {

enum class TrainingPrecision {
  Float32,   ///< every op in float32 (the default; the official recipe: "no fp16", spec §4)
  BFloat16,  ///< products and convolutions in bfloat16 under autocast, float32 islands (see above)
};
const std::vector<std::pair<const char*, TrainingPrecision>>& training_precision_names();
const char* training_precision_name(TrainingPrecision p);

/// While alive, autocast to bfloat16 on `device`'s type (CPU or CUDA) when `precision` is BFloat16; nothing for
/// Float32. The previous autocast state comes back on exit. Autocast's cast cache is off inside: a weight's cast
/// made in the history pass (no gradient recorded) would be reused by the current frame's forward and cut that
/// weight's gradient (every backbone weight's, in a training step).
class AutocastScope {
 public:
  AutocastScope(TrainingPrecision precision, const torch::Device& device);
  ~AutocastScope();
  AutocastScope(const AutocastScope&) = delete;
  AutocastScope& operator=(const AutocastScope&) = delete;

 private:
  bool active_ = false;
  c10::DeviceType type_ = c10::DeviceType::CPU;
  bool was_enabled_ = false;
  bool was_cache_enabled_ = true;
  c10::ScalarType was_dtype_ = c10::ScalarType::Float;
};

/// A float32 island: while alive, autocast is off for the ops called on the CPU and CUDA, whatever scope encloses
/// it. The custom ops open one around their ATen calls; their inputs go through float32_input.
class Float32Island {
 public:
  Float32Island();

 private:
  c10::impl::ExcludeDispatchKeyGuard no_autocast_;
};

/// `t` in float32 when it holds a reduced-precision float type (bfloat16, half), else `t` itself. Differentiable:
/// the gradient goes back in the input's type.
torch::Tensor float32_input(const torch::Tensor& t);
/// The type float32_input gives a tensor of type `t`: float32 for bfloat16 and half, else `t`.
c10::ScalarType float32_type(c10::ScalarType t);

}  // namespace cvtocc
