#include "cvtocc/train/adamw.h"

#include <cmath>
#include <map>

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
      if (cfg_.weight_decay != 0) p.mul_(1 - lr * cfg_.weight_decay);
      s.step += 1;
      const double bc1 = 1 - std::pow(b1, static_cast<double>(s.step));
      const double bc2 = 1 - std::pow(b2, static_cast<double>(s.step));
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
      if (!s.exp_avg.defined()) continue;
      const auto& name = groups_[g].params[i].first;
      out.emplace_back("optimizer/exp_avg/" + name, s.exp_avg);
      out.emplace_back("optimizer/exp_avg_sq/" + name, s.exp_avg_sq);
      out.emplace_back("optimizer/step/" + name, torch::tensor(s.step, torch::kInt64));
    }
  }
  return out;
}

void AdamW::load_state(const NamedTensors& tensors, const std::string& source) {
  std::map<std::string, std::pair<size_t, size_t>> where;
  for (size_t g = 0; g < groups_.size(); ++g) {
    for (size_t i = 0; i < groups_[g].params.size(); ++i) where[groups_[g].params[i].first] = {g, i};
    for (auto& s : slots_[g]) s = Slot{};
  }
  for (const auto& [key, t] : tensors) {
    std::string kind, name;
    for (const char* k : {"exp_avg_sq", "exp_avg", "step"}) {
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
    if (kind == "step") {
      s.step = t.item<int64_t>();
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
}

std::vector<torch::Tensor> AdamW::parameters() const {
  std::vector<torch::Tensor> out;
  for (const auto& g : groups_) {
    for (const auto& [name, p] : g.params) out.push_back(p);
  }
  return out;
}

StepResult guarded_step(AdamW& optimizer, double loss_value, double max_norm) {
  StepResult r;
  if (!std::isfinite(loss_value)) {
    r.skipped_because = "non-finite loss";
    optimizer.zero_grad();
    return r;
  }
  // The total L2 norm over all gradients (clip_grad_norm_), computed in double.
  double sq = 0.0;
  std::vector<torch::Tensor> grads;
  for (const auto& p : optimizer.parameters()) {
    if (!p.grad().defined()) continue;
    grads.push_back(p.grad());
    sq += p.grad().to(torch::kFloat64).pow(2).sum().item<double>();
  }
  r.grad_norm = std::sqrt(sq);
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
