// AdamW with parameter groups (spec §4): decoupled weight decay on every parameter, the backbone at a reduced
// learning rate, and an optimizer state that is plain named tensors so that checkpoints store it exactly.
// The update is torch.optim.AdamW's (amsgrad off); a test compares it with torch::optim::AdamW.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>
#include <torch/types.h>

#include "cvtocc/config/run_config.h"
#include "cvtocc/data/npy.h"

namespace cvtocc {

struct ParamGroup {
  std::string name;     ///< "backbone", "others"
  double lr_mult = 1.0;
  std::vector<std::pair<std::string, torch::Tensor>> params;  ///< official names
};

/// The trainable parameters of `model` (requires_grad) in two groups: names under img_backbone. with
/// `backbone_lr_mult`, everything else with 1. Frozen parameters are left out (they never get gradients).
std::vector<ParamGroup> parameter_groups(const torch::nn::Module& model, double backbone_lr_mult);

class AdamW {
 public:
  AdamW(std::vector<ParamGroup> groups, const OptimizerConfig& cfg);

  /// Sets every group's learning rate to base_lr × its multiplier.
  void set_lr(double base_lr);
  void zero_grad();
  /// One update of every parameter that has a gradient.
  void step();
  /// Each contiguous float CPU parameter updated in one pass of its own (default), or with the reference's
  /// five ATen calls per parameter (torch.optim.AdamW's formulation); equal to rounding (a test compares them).
  /// Also picks guarded_step's gradient norm (gradient_norm or gradient_norm_reference).
  void set_fused(bool on) { fused_ = on; }
  bool fused() const { return fused_; }

  /// The state as named tensors: "optimizer/exp_avg/<name>", "optimizer/exp_avg_sq/<name>",
  /// "optimizer/step/<name>" (int64 scalar) for every parameter updated at least once, and
  /// "optimizer/gradient_defined/<name>" (int64 scalar 1) for a parameter that has a gradient but no update yet
  /// (its steps so far skipped as non-finite).
  ///
  /// Which parameters have a gradient is state too: zero_grad() zeroes a gradient and keeps it, so a parameter
  /// that got a gradient once is updated in every later step (decay and momentum with a zero gradient, as
  /// torch.optim.AdamW does after zero_grad(set_to_none=False)), even in a step that gives it none (a frame
  /// without history leaves the refinement's parameters out). A parameter is taken to have one exactly when it
  /// has an update or a "gradient_defined" entry (one with an update always has a gradient: nothing sets a
  /// gradient back to none). Checkpoints written before the entry existed read the same, except where a
  /// parameter's every step so far had been skipped as non-finite: that gradient was not recorded then.
  NamedTensors state() const;
  /// Restores state(), the parameters' gradients included: a zero gradient for every parameter that had one
  /// when state() was taken, none for the others, so that a resumed run updates the same parameters as the run
  /// that wrote the checkpoint. An unknown name or a mis-shaped tensor is an input Error naming `source`.
  void load_state(const NamedTensors& tensors, const std::string& source);

  const std::vector<ParamGroup>& groups() const { return groups_; }
  std::vector<torch::Tensor> parameters() const;

 private:
  struct Slot {
    torch::Tensor exp_avg, exp_avg_sq;
    int64_t step = 0;
  };
  std::vector<ParamGroup> groups_;
  OptimizerConfig cfg_;
  std::vector<double> lrs_;
  std::vector<std::vector<Slot>> slots_;  ///< per group, per parameter
  bool fused_ = true;
};

/// The L2 norm of all `grads` together, accumulated in double: one pass per float tensor (no double copy).
double gradient_norm(const std::vector<torch::Tensor>& grads);
/// The reference: each gradient converted to double, squared and summed by ATen.
double gradient_norm_reference(const std::vector<torch::Tensor>& grads);

/// The step guard of the training loop: backward has run; clips the gradients to `max_norm` (0 = no clipping)
/// and applies the step unless the loss or the gradient norm is non-finite.
struct StepResult {
  bool applied = false;
  double grad_norm = 0.0;  ///< before clipping
  std::string skipped_because;  ///< "non-finite loss", "non-finite gradient"
};
StepResult guarded_step(AdamW& optimizer, double loss_value, double max_norm);

}  // namespace cvtocc
