// Data parallelism over a Communicator: parameters broadcast from rank 0, gradients summed in buckets.
//
// Gradients are summed over the ranks in buckets of about 25 MiB (as DDP's default), in reverse parameter
// order, the order the backward pass finishes them in. With overlap on (enable_overlap), a hook on each
// parameter's gradient accumulator launches a bucket's all-reduce as soon as the step's last backward has
// finished every gradient in it, while the backward goes on with the layers below; reduce() then launches the
// buckets left (those with a parameter this rank gave no gradient, zero-filled) and waits. The ranks launch the
// buckets in the same order, as c10d requires. A parameter that got a gradient on some rank but not on another
// (the temporal fusion is bypassed on a sample without history) takes zeros on the others; one that got none
// anywhere keeps no gradient, so AdamW skips it on every rank exactly as a single process skips it. BatchNorm
// statistics stay per rank; the trainer broadcasts rank 0's buffers before each step, as PyTorch's
// DistributedDataParallel does by default (no SyncBN).
#pragma once

#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include <torch/types.h>

#include "cvtocc/distributed/process_group.h"

namespace torch::autograd {
struct Node;
}

namespace cvtocc {

/// Copies rank 0's tensors into every rank's (in place, no autograd record).
void broadcast_from_root(Communicator& comm, const std::vector<torch::Tensor>& tensors, const std::string& what);

class GradientAllReduce {
 public:
  explicit GradientAllReduce(std::vector<torch::Tensor> parameters, int64_t bucket_bytes = int64_t(25) << 20);
  ~GradientAllReduce();
  GradientAllReduce(const GradientAllReduce&) = delete;
  GradientAllReduce& operator=(const GradientAllReduce&) = delete;

  /// Registers the hooks that launch buckets during the backward through `comm` (nothing in a world of one).
  void enable_overlap(Communicator& comm, const std::string& what);
  bool overlapping() const { return comm_ != nullptr; }
  /// The next backward, from `loss`, is the step's last: its finished buckets are launched at once. The
  /// parameters `loss` does not depend on (found by walking its autograd graph, as DDP's
  /// find_unused_parameters does) count as finished already; an undefined `loss` means no backward follows.
  void arm(const torch::Tensor& loss);

  /// Sums every parameter's gradient over the ranks and divides it by `divisor` (what overlap launched, and the
  /// rest). Nothing at all in a world of one with divisor 1.
  void reduce(Communicator& comm, double divisor, const std::string& what);

  int64_t buckets() const { return static_cast<int64_t>(buckets_.size()); }
  /// Buckets the last reduce() found launched by the backward's hooks (overlapped).
  int64_t overlapped_buckets() const { return overlapped_; }

 private:
  void on_gradient_ready(size_t param);
  void launch(size_t bucket);

  std::vector<torch::Tensor> params_;
  std::vector<std::vector<size_t>> buckets_;  ///< parameter indices, one dtype and device per bucket
  std::vector<size_t> bucket_of_;
  // Overlap state, reset by reduce().
  Communicator* comm_ = nullptr;
  std::string what_;
  std::vector<std::shared_ptr<torch::autograd::Node>> accumulators_;  ///< held, so that the hooks stay
  std::vector<uintptr_t> hook_keys_;  ///< removed with this object (the hooks point at it)
  std::unordered_map<const torch::autograd::Node*, size_t> param_of_accumulator_;  ///< accumulators_ -> parameter
  bool armed_ = false;
  std::vector<bool> ready_;
  std::vector<bool> zero_filled_;  ///< gradients this rank did not have, filled with zeros for a bucket
  std::vector<size_t> pending_;  ///< per bucket: gradients not yet finished
  size_t launched_ = 0;          ///< buckets launched, in order
  std::vector<torch::Tensor> flats_;
  std::vector<PendingCollective> works_;
  int64_t overlapped_ = 0;
};

/// The reference: one all-reduce per parameter, no buckets (for the tests).
void reduce_gradients_reference(Communicator& comm, const std::vector<torch::Tensor>& parameters, double divisor,
                                const std::string& what);

}  // namespace cvtocc
