// Data parallelism over a Communicator: parameters broadcast from rank 0, gradients summed in buckets.
//
// Gradients are all-reduced after the backward pass, bucket by bucket (about 25 MiB each, as DDP's default),
// every bucket launched before any is waited for; they are not overlapped with the backward itself. A
// parameter that got a gradient on some rank but not on another (the temporal fusion is bypassed on a sample
// without history) takes zeros on the others; one that got none anywhere keeps no gradient, so AdamW skips it
// on every rank exactly as a single process skips it. BatchNorm statistics stay per rank, and the buffers are
// broadcast from rank 0 before each step, as PyTorch's DistributedDataParallel does by default (no SyncBN).
#pragma once

#include <string>
#include <vector>

#include <torch/types.h>

#include "cvtocc/distributed/process_group.h"

namespace cvtocc {

/// Copies rank 0's tensors into every rank's (in place, no autograd record).
void broadcast_from_root(Communicator& comm, const std::vector<torch::Tensor>& tensors, const std::string& what);

class GradientAllReduce {
 public:
  explicit GradientAllReduce(std::vector<torch::Tensor> parameters, int64_t bucket_bytes = int64_t(25) << 20);

  /// Sums every parameter's gradient over the ranks and divides it by `divisor`. Nothing at all in a world of
  /// one with divisor 1.
  void reduce(Communicator& comm, double divisor, const std::string& what);

  int64_t buckets() const { return static_cast<int64_t>(buckets_.size()); }

 private:
  std::vector<torch::Tensor> params_;
  std::vector<std::vector<size_t>> buckets_;  ///< parameter indices, in order, one dtype and device per bucket
};

/// The reference: one all-reduce per parameter, no buckets (for the tests).
void reduce_gradients_reference(Communicator& comm, const std::vector<torch::Tensor>& parameters, double divisor,
                                const std::string& what);

}  // namespace cvtocc
