#include "cvtocc/models/state_dict.h"

#include <map>
#include <sstream>

#include "cvtocc/core/error.h"

namespace cvtocc {

StateDict state_dict(const torch::nn::Module& module) {
  StateDict out;
  for (const auto& p : module.named_parameters(true)) out.emplace_back(p.key(), p.value());
  for (const auto& b : module.named_buffers(true)) out.emplace_back(b.key(), b.value());
  return out;
}

namespace {
std::string shape_of(const torch::Tensor& t) {
  std::ostringstream s;
  s << t.sizes();
  return s.str();
}

void list(std::ostringstream& msg, const char* what, const std::vector<std::string>& keys) {
  if (keys.empty()) return;
  msg << "; " << keys.size() << ' ' << what << ": ";
  for (size_t i = 0; i < keys.size() && i < 10; ++i) msg << (i ? ", " : "") << keys[i];
  if (keys.size() > 10) msg << ", ...";
}
}  // namespace

void load_state_dict_strict(torch::nn::Module& module, const StateDict& tensors, const std::string& source,
                            const StrictLoadScope& scope) {
  // The scope's tensors under the names the file uses (the prefix removed).
  std::map<std::string, torch::Tensor> targets;
  for (auto& [k, v] : state_dict(module)) {
    if (k.compare(0, scope.prefix.size(), scope.prefix) != 0) continue;
    if (scope.include && !scope.include(k)) continue;
    targets.emplace(k.substr(scope.prefix.size()), v);
  }
  std::map<std::string, const torch::Tensor*> given;
  std::vector<std::string> unknown, missing, misshaped, mistyped;
  for (const auto& [k, v] : tensors) {
    if (!targets.count(k)) {
      unknown.push_back(k);
    } else {
      given[k] = &v;
    }
  }
  for (const auto& [k, t] : targets) {
    auto it = given.find(k);
    if (it == given.end()) {
      missing.push_back(k);
    } else if (it->second->sizes() != t.sizes()) {
      misshaped.push_back(k + " (file " + shape_of(*it->second) + ", model " + shape_of(t) + ")");
    } else if (it->second->scalar_type() != t.scalar_type()) {
      mistyped.push_back(k + " (file " + std::string(c10::toString(it->second->scalar_type())) + ", model " +
                         c10::toString(t.scalar_type()) + ")");
    }
  }
  if (!unknown.empty() || !missing.empty() || !misshaped.empty() || !mistyped.empty()) {
    std::ostringstream msg;
    msg << "weights do not match " << scope.what;
    list(msg, "unknown", unknown);
    list(msg, "missing", missing);
    list(msg, "mis-shaped", misshaped);
    list(msg, "mis-typed", mistyped);
    if (!mistyped.empty()) msg << " (convert the file to the model's dtype; nothing is cast silently)";
    throw input_error(source, ": ", msg.str());
  }
  torch::NoGradGuard no_grad;
  for (auto& [k, t] : targets) t.copy_(given.at(k)->to(t.device()));
}

}  // namespace cvtocc
