#include "cvtocc/train/adamw.h"

#include <cmath>
#include <algorithm>
#include <map>

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>

#include <torch/csrc/autograd/variable.h>
#include <torch/torch.h>

#include "cvtocc/core/error.h"

namespace cvtocc {

std::vector<ParamGroup> parameter_groups(const torch::nn::Module& model, double backbone_lr_mult) {
  ParamGroup backbone{"backbone", backbone_lr_mult, {}}, others{"others", 1.0, {}};
  for (const auto& item : model.named_parameters(/*recurse=*/true)) {
    if (!item.value().requires_grad()) continue;
    const bool in_backbone = item.key().rfind("img_backbone.", 0) == 0;
    (in_backbone ? backbone : others).params.emplace_back(item.key(), item.value());
  }
  std::vector<ParamGroup> groups;
  if (!backbone.params.empty()) groups.push_back(std::move(backbone));
  if (!others.params.empty()) groups.push_back(std::move(others));
  return groups;
}

AdamW::AdamW(std::vector<ParamGroup> groups, const OptimizerConfig& cfg) : groups_(std::move(groups)), cfg_(cfg) {
  for (const auto& g : groups_) {
    lrs_.push_back(cfg_.lr * g.lr_mult);
    slots_.emplace_back(g.params.size());
  }
}

void AdamW::set_lr(double base_lr) {
  for (size_t g = 0; g < groups_.size(); ++g) lrs_[g] = base_lr * groups_[g].lr_mult;
}

void AdamW::zero_grad() {
  for (auto& g : groups_) {
    for (auto& [name, p] : g.params) {
      if (p.grad().defined()) {
        p.mutable_grad().detach_();
        p.mutable_grad().zero_();
      }
    }
  }
}

namespace {

// One parameter's AdamW update in one pass over its elements: the same operations in the same order as the
// reference's ATen calls (decay, exp_avg, exp_avg_sq, denominator, step), in the parameter's own type. (ATen's
// vectorised add with alpha fuses exp_avg's multiply-add, which this loop does not: std::fma without the FMA
// instruction set is a library call that keeps the loop from vectorising, so the two differ by rounding.)
template <typename T>
void adamw_update(T* p, const T* g, T* m, T* v, int64_t n, bool decay, T keep, T b1, T one_minus_b1, T b2,
                  T one_minus_b2, T sqrt_bc2, T eps, T step_size) {
  at::parallel_for(0, n, 1 << 14, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      T pi = decay ? p[i] * keep : p[i];
      const T gi = g[i];
      const T mi = m[i] * b1 + one_minus_b1 * gi;
      const T vi = v[i] * b2 + one_minus_b2 * gi * gi;
      const T denom = std::sqrt(vi) / sqrt_bc2 + eps;
      pi = pi + step_size * mi / denom;
      m[i] = mi;
      v[i] = vi;
      p[i] = pi;
    }
  });
}

bool fusable(const torch::Tensor& p, const torch::Tensor& grad, const torch::Tensor& m, const torch::Tensor& v) {
  const auto type = p.scalar_type();
  return (type == torch::kFloat32 || type == torch::kFloat64) && p.device().is_cpu() && grad.scalar_type() == type &&
         grad.device().is_cpu() && p.is_contiguous() && grad.is_contiguous() && m.is_contiguous() &&
         v.is_contiguous() && !p.is_neg() && !p.is_conj();
}

}  // namespace

void AdamW::step() {
  torch::NoGradGuard no_grad;
  const double b1 = cfg_.beta1, b2 = cfg_.beta2;
  for (size_t g = 0; g < groups_.size(); ++g) {
    const double lr = lrs_[g];
    for (size_t i = 0; i < groups_[g].params.size(); ++i) {
      auto& p = groups_[g].params[i].second;
      if (!p.grad().defined()) continue;
      const auto& grad = p.grad();
      Slot& s = slots_[g][i];
      if (!s.exp_avg.defined()) {
        s.exp_avg = torch::zeros_like(p, torch::MemoryFormat::Preserve);
        s.exp_avg_sq = torch::zeros_like(p, torch::MemoryFormat::Preserve);
      }
      s.step += 1;
      const double bc1 = 1 - std::pow(b1, static_cast<double>(s.step));
      const double bc2 = 1 - std::pow(b2, static_cast<double>(s.step));
      if (fused_ && fusable(p, grad, s.exp_avg, s.exp_avg_sq)) {
        AT_DISPATCH_FLOATING_TYPES(p.scalar_type(), "adamw_update", [&] {
          using T = scalar_t;
          adamw_update<T>(p.data_ptr<T>(), grad.data_ptr<T>(), s.exp_avg.data_ptr<T>(), s.exp_avg_sq.data_ptr<T>(),
                          p.numel(), cfg_.weight_decay != 0, static_cast<T>(1 - lr * cfg_.weight_decay),
                          static_cast<T>(b1), static_cast<T>(1 - b1), static_cast<T>(b2), static_cast<T>(1 - b2),
                          static_cast<T>(std::sqrt(bc2)), static_cast<T>(cfg_.eps), static_cast<T>(-lr / bc1));
        });
        torch::autograd::impl::bump_version(p);  // written through data_ptr: as an in-place op would
        continue;
      }
      // The reference: torch.optim.AdamW's update as ATen calls.
      if (cfg_.weight_decay != 0) p.mul_(1 - lr * cfg_.weight_decay);
      s.exp_avg.mul_(b1).add_(grad, 1 - b1);
      s.exp_avg_sq.mul_(b2).addcmul_(grad, grad, 1 - b2);
      const auto denom = (s.exp_avg_sq.sqrt() / std::sqrt(bc2)).add_(cfg_.eps);
      p.addcdiv_(s.exp_avg, denom, -lr / bc1);
    }
  }
}

NamedTensors AdamW::state() const {
  NamedTensors out;
  for (size_t g = 0; g < groups_.size(); ++g) {
    for (size_t i = 0; i < groups_[g].params.size(); ++i) {
      const Slot& s = slots_[g][i];
      const auto& name = groups_[g].params[i].first;
      if (!s.exp_avg.defined()) {
        if (groups_[g].params[i].second.grad().defined()) {
          out.emplace_back("optimizer/gradient_defined/" + name, torch::tensor(int64_t{1}, torch::kInt64));
        }
        continue;
      }
      out.emplace_back("optimizer/exp_avg/" + name, s.exp_avg);
      out.emplace_back("optimizer/exp_avg_sq/" + name, s.exp_avg_sq);
      out.emplace_back("optimizer/step/" + name, torch::tensor(s.step, torch::kInt64));
    }
  }
  return out;
}

void AdamW::load_state(const NamedTensors& tensors, const std::string& source) {
  std::map<std::string, std::pair<size_t, size_t>> where;
  std::vector<std::vector<bool>> gradient_defined;
  for (size_t g = 0; g < groups_.size(); ++g) {
    for (size_t i = 0; i < groups_[g].params.size(); ++i) where[groups_[g].params[i].first] = {g, i};
    for (auto& s : slots_[g]) s = Slot{};
    gradient_defined.emplace_back(groups_[g].params.size(), false);
  }
  for (const auto& [key, t] : tensors) {
    std::string kind, name;
    for (const char* k : {"exp_avg_sq", "exp_avg", "step", "gradient_defined"}) {
      const std::string prefix = std::string("optimizer/") + k + "/";
      if (key.rfind(prefix, 0) == 0) {
        kind = k;
        name = key.substr(prefix.size());
        break;
      }
    }
    if (kind.empty()) throw input_error(source, ": unexpected optimizer tensor '", key, "'");
    const auto it = where.find(name);
    if (it == where.end()) {
      throw input_error(source, ": optimizer state for '", name, "', which is not a trainable parameter of this model");
    }
    const auto& p = groups_[it->second.first].params[it->second.second].second;
    Slot& s = slots_[it->second.first][it->second.second];
    if (kind == "step" || kind == "gradient_defined") {
      if (t.numel() != 1) throw input_error(source, ": optimizer tensor '", key, "' is not a scalar");
      if (kind == "step") s.step = t.item<int64_t>();
      if (kind == "gradient_defined") gradient_defined[it->second.first][it->second.second] = true;
      continue;
    }
    if (t.sizes() != p.sizes()) {
      throw input_error(source, ": optimizer tensor '", key, "' has shape ", t.sizes(), ", the parameter ", p.sizes());
    }
    (kind == "exp_avg" ? s.exp_avg : s.exp_avg_sq) = t.to(p.options()).clone();
  }
  for (size_t g = 0; g < groups_.size(); ++g) {
    for (size_t i = 0; i < slots_[g].size(); ++i) {
      const Slot& s = slots_[g][i];
      if (s.exp_avg.defined() != s.exp_avg_sq.defined() || (s.exp_avg.defined() && s.step == 0)) {
        throw input_error(source, ": incomplete optimizer state for '", groups_[g].params[i].first, "'");
      }
    }
  }
  // The gradients as the run that wrote the state had them (state()): zero where one existed, none elsewhere.
  torch::NoGradGuard no_grad;
  for (size_t g = 0; g < groups_.size(); ++g) {
    for (size_t i = 0; i < slots_[g].size(); ++i) {
      auto p = groups_[g].params[i].second;
      if (slots_[g][i].exp_avg.defined() || gradient_defined[g][i]) {
        if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p, torch::MemoryFormat::Preserve);
        p.mutable_grad().detach_();
        p.mutable_grad().zero_();
      } else {
        p.mutable_grad() = torch::Tensor();
      }
    }
  }
}

std::vector<torch::Tensor> AdamW::parameters() const {
  std::vector<torch::Tensor> out;
  for (const auto& g : groups_) {
    for (const auto& [name, p] : g.params) out.push_back(p);
  }
  return out;
}

namespace {
// One gradient's squared L2 norm the reference way: converted to double, squared and summed by ATen.
double squared_norm_reference(const torch::Tensor& g) { return g.to(torch::kFloat64).pow(2).sum().item<double>(); }
}  // namespace

double gradient_norm(const std::vector<torch::Tensor>& grads) {
  double sq = 0.0;
  for (const auto& g : grads) {
    if (g.scalar_type() != torch::kFloat32 || !g.is_contiguous() || !g.device().is_cpu()) {
      sq += squared_norm_reference(g);
      continue;
    }
    const float* x = g.data_ptr<float>();
    // Per-chunk double sums, added in chunk order: the same result for any thread count.
    constexpr int64_t kChunk = 1 << 14;
    const int64_t n = g.numel(), chunks = (n + kChunk - 1) / kChunk;
    std::vector<double> partial(static_cast<size_t>(chunks), 0.0);
    at::parallel_for(0, chunks, 1, [&](int64_t begin, int64_t end) {
      for (int64_t c = begin; c < end; ++c) {
        double acc = 0.0;
        for (int64_t i = c * kChunk, e = std::min(n, (c + 1) * kChunk); i < e; ++i) {
          const double v = x[i];
          acc += v * v;
        }
        partial[static_cast<size_t>(c)] = acc;
      }
    });
    for (double p : partial) sq += p;
  }
  return std::sqrt(sq);
}

double gradient_norm_reference(const std::vector<torch::Tensor>& grads) {
  double sq = 0.0;
  for (const auto& g : grads) sq += squared_norm_reference(g);
  return std::sqrt(sq);
}

StepResult guarded_step(AdamW& optimizer, double loss_value, double max_norm) {
  StepResult r;
  if (!std::isfinite(loss_value)) {
    r.skipped_because = "non-finite loss";
    optimizer.zero_grad();
    return r;
  }
  // The total L2 norm over all gradients (clip_grad_norm_), computed in double.
  std::vector<torch::Tensor> grads;
  for (const auto& p : optimizer.parameters()) {
    if (p.grad().defined()) grads.push_back(p.grad());
  }
  r.grad_norm = optimizer.fused() ? gradient_norm(grads) : gradient_norm_reference(grads);
  if (!std::isfinite(r.grad_norm)) {
    r.skipped_because = "non-finite gradient";
    optimizer.zero_grad();
    return r;
  }
  if (max_norm > 0) {
    const double coef = max_norm / (r.grad_norm + 1e-6);
    if (coef < 1) {
      torch::NoGradGuard no_grad;
      for (auto& g : grads) g.mul_(coef);
    }
  }
  optimizer.step();
  r.applied = true;
  return r;
}

}  // namespace cvtocc
