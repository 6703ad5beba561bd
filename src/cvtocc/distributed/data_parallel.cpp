#include "cvtocc/distributed/data_parallel.h"

#include <torch/csrc/autograd/function.h>
#include <torch/csrc/autograd/function_hook.h>
#include <torch/csrc/autograd/variable.h>
#include <torch/torch.h>

#include <unordered_set>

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
    : params_(std::move(parameters)), bucket_of_(params_.size()) {
  int64_t bytes = 0;
  for (size_t k = params_.size(); k-- > 0;) {  // the last layers' gradients are finished first
    const auto& p = params_[k];
    const int64_t b = p.numel() * static_cast<int64_t>(p.element_size());
    const bool fits = !buckets_.empty() && bytes + b <= bucket_bytes &&
                      params_[buckets_.back().front()].scalar_type() == p.scalar_type() &&
                      params_[buckets_.back().front()].device() == p.device();
    if (!fits) {
      buckets_.emplace_back();
      bytes = 0;
    }
    buckets_.back().push_back(k);
    bucket_of_[k] = buckets_.size() - 1;
    bytes += b;
  }
}

GradientAllReduce::~GradientAllReduce() {
  for (size_t k = 0; k < accumulators_.size(); ++k) accumulators_[k]->del_post_hook(hook_keys_[k]);
}

namespace {

// Calls back after AccumulateGrad has written the parameter's gradient.
struct GradientReadyHook : torch::autograd::FunctionPostHook {
  explicit GradientReadyHook(std::function<void()> f) : f_(std::move(f)) {}
  torch::autograd::variable_list operator()(const torch::autograd::variable_list& outputs,
                                            const torch::autograd::variable_list& /*inputs*/) override {
    f_();
    return outputs;
  }
  std::function<void()> f_;
};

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

void copy_back(const std::vector<torch::Tensor>& params, const std::vector<size_t>& members, torch::Tensor& flat,
               double divisor) {
  if (divisor != 1.0) flat.div_(divisor);
  int64_t offset = 0;
  for (size_t i : members) {
    auto g = params[i].grad();
    const int64_t n = g.numel();
    g.copy_(flat.narrow(0, offset, n).view_as(g));
    offset += n;
  }
}

}  // namespace

void GradientAllReduce::enable_overlap(Communicator& comm, const std::string& what) {
  if (comm.size() == 1 || comm_) return;
  comm_ = &comm;
  what_ = what;
  ready_.assign(params_.size(), false);
  zero_filled_.assign(params_.size(), false);
  pending_.resize(buckets_.size());
  for (size_t b = 0; b < buckets_.size(); ++b) pending_[b] = buckets_[b].size();
  flats_.resize(buckets_.size());
  works_.resize(buckets_.size());
  for (size_t i = 0; i < params_.size(); ++i) {
    if (!params_[i].requires_grad()) continue;
    auto acc = torch::autograd::impl::grad_accumulator(params_[i]);
    hook_keys_.push_back(acc->add_post_hook(std::make_unique<GradientReadyHook>([this, i] { on_gradient_ready(i); })));
    param_of_accumulator_.emplace(acc.get(), i);
    accumulators_.push_back(std::move(acc));
  }
}

void GradientAllReduce::arm(const torch::Tensor& loss) {
  if (!comm_) return;
  armed_ = true;
  // The parameters whose gradient accumulators the loss's graph reaches get their gradient from this backward;
  // the others are final now.
  std::vector<bool> reached(params_.size(), false);
  if (loss.defined() && loss.grad_fn()) {
    std::vector<const torch::autograd::Node*> stack{loss.grad_fn().get()};
    std::unordered_set<const torch::autograd::Node*> seen{stack.back()};
    while (!stack.empty()) {
      const auto* node = stack.back();
      stack.pop_back();
      if (const auto it = param_of_accumulator_.find(node); it != param_of_accumulator_.end()) reached[it->second] = true;
      for (const auto& edge : node->next_edges()) {
        const auto* next = edge.function.get();
        if (next && seen.insert(next).second) stack.push_back(next);
      }
    }
  }
  for (size_t i = 0; i < params_.size(); ++i) {
    if (!reached[i]) on_gradient_ready(i);
  }
}

void GradientAllReduce::on_gradient_ready(size_t i) {
  if (!armed_ || ready_[i]) return;
  ready_[i] = true;
  --pending_[bucket_of_[i]];
  while (launched_ < buckets_.size() && pending_[launched_] == 0) launch(launched_++);
}

void GradientAllReduce::launch(size_t b) {
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> parts;
  for (size_t i : buckets_[b]) {
    if (!params_[i].grad().defined()) {  // a parameter this rank gives no gradient in this step
      auto p = params_[i];
      p.mutable_grad() = torch::zeros_like(p, torch::MemoryFormat::Contiguous);
      zero_filled_[i] = true;
    }
    parts.push_back(params_[i].grad().reshape({-1}));
  }
  flats_[b] = torch::cat(parts);
  works_[b] = comm_->all_reduce_sum_async(flats_[b], what_);
}

void GradientAllReduce::reduce(Communicator& comm, double divisor, const std::string& what) {
  if (comm.size() == 1 && divisor == 1.0) return;
  torch::NoGradGuard no_grad;
  if (!comm_ || !armed_) {
    // Without overlap: which gradients exist first, then every bucket.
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
    for (size_t b = 0; b < flats.size(); ++b) copy_back(params_, members[b], flats[b], divisor);
    return;
  }
  // Overlap: the backward launched buckets [0, launched_); the rest go now, zero-filled where this rank has no
  // gradient, then which gradients exist anywhere (after every bucket, in the same order on every rank).
  overlapped_ = static_cast<int64_t>(launched_);
  std::vector<double> had(params_.size());
  while (launched_ < buckets_.size()) launch(launched_++);
  for (size_t i = 0; i < params_.size(); ++i) had[i] = zero_filled_[i] ? 0.0 : 1.0;
  const auto anywhere = comm.all_reduce_sum(had, what + " (which gradients exist)");
  for (size_t b = 0; b < buckets_.size(); ++b) {
    works_[b].wait();
    copy_back(params_, buckets_[b], flats_[b], divisor);
    flats_[b] = torch::Tensor();
  }
  // A gradient no rank had was zero-filled everywhere, so its sum is exactly zero: it goes back to none.
  for (size_t i = 0; i < params_.size(); ++i) {
    if (anywhere[i] < 0.5) {
      auto p = params_[i];
      p.mutable_grad() = torch::Tensor();
    }
  }
  armed_ = false;
  launched_ = 0;
  std::fill(ready_.begin(), ready_.end(), false);
  std::fill(zero_filled_.begin(), zero_filled_.end(), false);
  for (size_t b = 0; b < buckets_.size(); ++b) pending_[b] = buckets_[b].size();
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
