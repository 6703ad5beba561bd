#include "cvtocc/core/precision.h"
#include "cvtocc/core/autocast_state.h"

#include <ATen/autocast_mode.h>
#include <torch/version.h>

namespace cvtocc {

const std::vector<std::pair<const char*, TrainingPrecision>>& training_precision_names() {
  static const std::vector<std::pair<const char*, TrainingPrecision>> names{
      {"float32", TrainingPrecision::Float32}, {"bfloat16", TrainingPrecision::BFloat16}};
  return names;
}

const char* training_precision_name(TrainingPrecision p) {
  for (const auto& [name, value] : training_precision_names()) {
    if (value == p) return name;
  }
  return "?";
}

namespace {

// LibTorch 2.4 made autocast's switches per device type; the CPU and CUDA ones before it are deprecated there.
#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 4)
bool autocast_enabled(c10::DeviceType t) { return at::autocast::is_autocast_enabled(t); }
void set_autocast(c10::DeviceType t, bool on) { at::autocast::set_autocast_enabled(t, on); }
c10::ScalarType autocast_dtype(c10::DeviceType t) { return at::autocast::get_autocast_dtype(t); }
void set_autocast_dtype(c10::DeviceType t, c10::ScalarType d) { at::autocast::set_autocast_dtype(t, d); }
#else
bool autocast_enabled(c10::DeviceType t) {
  return t == c10::DeviceType::CUDA ? at::autocast::is_enabled() : at::autocast::is_cpu_enabled();
}
void set_autocast(c10::DeviceType t, bool on) {
  if (t == c10::DeviceType::CUDA) {
    at::autocast::set_enabled(on);
  } else {
    at::autocast::set_cpu_enabled(on);
  }
}
c10::ScalarType autocast_dtype(c10::DeviceType t) {
  return t == c10::DeviceType::CUDA ? at::autocast::get_autocast_gpu_dtype() : at::autocast::get_autocast_cpu_dtype();
}
void set_autocast_dtype(c10::DeviceType t, c10::ScalarType d) {
  if (t == c10::DeviceType::CUDA) {
    at::autocast::set_autocast_gpu_dtype(d);
  } else {
    at::autocast::set_autocast_cpu_dtype(d);
  }
}
#endif

c10::DispatchKeySet autocast_keys() {
  return c10::DispatchKeySet({c10::DispatchKey::AutocastCPU, c10::DispatchKey::AutocastCUDA});
}

}  // namespace

AutocastScope::AutocastScope(TrainingPrecision precision, const torch::Device& device) {
  if (precision != TrainingPrecision::BFloat16) return;
  TORCH_CHECK(device.is_cpu() || device.is_cuda(), "train.precision bfloat16: autocast runs on the CPU and CUDA, not ",
              device);
  type_ = device.type();
  was_enabled_ = autocast_enabled(type_);
  was_dtype_ = autocast_dtype(type_);
  was_cache_enabled_ = at::autocast::is_autocast_cache_enabled();
  at::autocast::set_autocast_cache_enabled(false);
  set_autocast_dtype(type_, c10::ScalarType::BFloat16);
  set_autocast(type_, true);
  at::autocast::increment_nesting();
  active_ = true;
}

AutocastScope::~AutocastScope() {
  if (!active_) return;
  set_autocast(type_, was_enabled_);
  set_autocast_dtype(type_, was_dtype_);
  at::autocast::set_autocast_cache_enabled(was_cache_enabled_);
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
}

Float32Island::Float32Island() : no_autocast_(autocast_keys()) {}

std::optional<c10::ScalarType> active_autocast_type(const torch::Device& device) {
  if (!device.is_cpu() && !device.is_cuda()) return std::nullopt;
  const auto key = device.is_cuda() ? c10::DispatchKey::AutocastCUDA : c10::DispatchKey::AutocastCPU;
  if (!autocast_enabled(device.type()) || c10::impl::tls_is_dispatch_key_excluded(key)) return std::nullopt;
  return autocast_dtype(device.type());
}

c10::ScalarType float32_type(c10::ScalarType t) {
  return t == c10::ScalarType::BFloat16 || t == c10::ScalarType::Half ? c10::ScalarType::Float : t;
}

torch::Tensor float32_input(const torch::Tensor& t) {
  if (!t.defined()) return t;
  const auto s = t.scalar_type();
  return float32_type(s) != s ? t.to(float32_type(s)) : t;
}

}  // namespace cvtocc
