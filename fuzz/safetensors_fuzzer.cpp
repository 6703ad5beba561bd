// Safetensors weights and checkpoints (data/safetensors).
#include "cvtocc/data/safetensors.h"
#include "fuzz_target.h"

void cvtocc::fuzz::read_input(const std::string& bytes) {
  const auto file = parse_safetensors(bytes, "fuzz.safetensors");
  for (const auto& named : file.tensors) named.second.sum();  // touch every tensor's storage
}
