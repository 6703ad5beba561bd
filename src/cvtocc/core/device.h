// Where tensors live (issue 16): the global --device option, resolved against this build and this machine.
// The convention every layer follows: images, labels, features, BEVs, parameters and optimizer state live on
// the compute device; camera matrices and poses (float64, a few hundred bytes a frame) stay on the host,
// where the geometry reads them, and are moved to the device where a device op consumes them. Checkpoints,
// weights and prediction files are written from host copies and load onto any device.
#pragma once

#include <string>

#include <c10/core/Device.h>

namespace at {
class Tensor;
}

namespace cvtocc {

/// What a device request is resolved against.
struct DeviceAvailability {
  bool cuda_build = false;  ///< compiled against a LibTorch with CUDA
  int cuda_devices = 0;     ///< CUDA devices visible now
  std::string torch_version;
};

/// This build and this machine.
DeviceAvailability device_availability();

/// Resolves a --device value: "cpu", "cuda" (= cuda:0), "cuda:N", or "auto" (cuda:0 when the build and the
/// machine have CUDA, else cpu). A request this build or machine cannot honour is a usage Error, one line
/// that says why ("--device cuda: this cvtocc is built against LibTorch 1.13.1 for the CPU only ...").
c10::Device resolve_device(const std::string& spec, const DeviceAvailability& available);
/// resolve_device against device_availability().
c10::Device resolve_device(const std::string& spec);

/// "cpu", "cuda:0": what reports and logs record.
std::string device_name(const c10::Device& device);

/// Waits until the work queued on `device` has finished (CUDA runs asynchronously); nothing on the CPU. Timers
/// around device work call it first.
void synchronize(const c10::Device& device);

}  // namespace cvtocc
