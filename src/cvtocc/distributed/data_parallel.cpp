#include "cvtocc/distributed/data_parallel.h"

#include <torch/torch.h>

namespace cvtocc {

void broadcast_from_root(Communicator& comm, const std::vector<torch::Tensor>& tensors, const std::string& what) {
  if (comm.size() == 1 || tensors.empty()) return;
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> flat;
  for (const auto& t : tensors) flat.push_back(t.detach().contiguous().clone());
  comm.broadcast(flat, 0, what);
  for (size_t i = 0; i < tensors.size(); ++i) tensors[i].detach().copy_(flat[i]);
}

GradientAllReduce::GradientAllReduce(std::vector<torch::Tensor> parameters, int64_t bucket_bytes)
    : params_(std::move(parameters)) {
  int64_t bytes = 0;
  for (size_t i = 0; i < params_.size(); ++i) {
    const auto& p = params_[i];
    const int64_t b = p.numel() * static_cast<int64_t>(p.element_size());
    const bool fits = !buckets_.empty() && bytes + b <= bucket_bytes &&
                      params_[buckets_.back().front()].scalar_type() == p.scalar_type() &&
                      params_[buckets_.back().front()].device() == p.device();
    if (!fits) {
      buckets_.emplace_back();
      bytes = 0;
    }
    buckets_.back().push_back(i);
    bytes += b;
  }
}

namespace {

// Which parameters have a gradient on some rank; those get a zero gradient where theirs is missing.
std::vector<bool> gradients_anywhere(Communicator& comm, const std::vector<torch::Tensor>& params,
                                     const std::string& what) {
  std::vector<double> has(params.size());
  for (size_t i = 0; i < params.size(); ++i) has[i] = params[i].grad().defined() ? 1.0 : 0.0;
  has = comm.all_reduce_sum(has, what + " (which gradients exist)");
  std::vector<bool> any(params.size());
  for (size_t i = 0; i < params.size(); ++i) {
    any[i] = has[i] > 0.5;
    if (any[i] && !params[i].grad().defined()) {
      auto p = params[i];
      p.mutable_grad() = torch::zeros_like(p, torch::MemoryFormat::Contiguous);
    }
  }
  return any;
}

}  // namespace

void GradientAllReduce::reduce(Communicator& comm, double divisor, const std::string& what) {
  if (comm.size() == 1 && divisor == 1.0) return;
  torch::NoGradGuard no_grad;
  const auto any = gradients_anywhere(comm, params_, what);
  std::vector<torch::Tensor> flats;
  std::vector<std::vector<size_t>> members;
  for (const auto& bucket : buckets_) {
    std::vector<size_t> with;
    std::vector<torch::Tensor> parts;
    for (size_t i : bucket) {
      if (!any[i]) continue;
      with.push_back(i);
      parts.push_back(params_[i].grad().reshape({-1}));
    }
    if (with.empty()) continue;
    flats.push_back(torch::cat(parts));
    members.push_back(std::move(with));
  }
  comm.all_reduce_sum(flats, what);
  for (size_t b = 0; b < flats.size(); ++b) {
    if (divisor != 1.0) flats[b].div_(divisor);
    int64_t offset = 0;
    for (size_t i : members[b]) {
      auto g = params_[i].grad();
      const int64_t n = g.numel();
      g.copy_(flats[b].narrow(0, offset, n).view_as(g));
      offset += n;
    }
  }
}

void reduce_gradients_reference(Communicator& comm, const std::vector<torch::Tensor>& parameters, double divisor,
                                const std::string& what) {
  torch::NoGradGuard no_grad;
  const auto any = gradients_anywhere(comm, parameters, what);
  for (size_t i = 0; i < parameters.size(); ++i) {
    if (!any[i]) continue;
    std::vector<torch::Tensor> one{parameters[i].grad()};
    comm.all_reduce_sum(one, what);
    if (divisor != 1.0) one[0].div_(divisor);
  }
}

}  // namespace cvtocc
