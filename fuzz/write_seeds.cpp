// Writes the seed inputs of the npy and safetensors fuzzers with the project's own writers (the other seeds come
// from `cvtocc synth` and `cvtocc baseline`: fuzz/make_seed_corpus.sh).
//   write_seeds CORPUS_DIR
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>

#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/data/npy.h"
#include "cvtocc/data/safetensors.h"

namespace fs = std::filesystem;

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: write_seeds CORPUS_DIR\n");
    return 2;
  }
  const fs::path root = argv[1];
  fs::create_directories(root / "npy_fuzzer");
  fs::create_directories(root / "safetensors_fuzzer");
  torch::manual_seed(0);
  const std::map<std::string, torch::Tensor> arrays = {
      {"float32_2x3", torch::randn({2, 3})},
      {"float64_4", torch::randn({4}, torch::kFloat64)},
      {"uint8_4x4x2", torch::randint(0, 16, {4, 4, 2}).to(torch::kUInt8)},
      {"int64_scalar", torch::tensor(7, torch::kInt64)},
      {"bool_3", torch::tensor({true, false, true})},
      {"int32_empty", torch::zeros({0, 3}, torch::kInt32)},
  };
  for (const auto& [name, t] : arrays) {
    cvtocc::write_text_atomically(root / "npy_fuzzer" / (name + ".npy"), cvtocc::serialize_npy(t));
  }
  // A weights file (official-style names) and a checkpoint-like one (optimizer and RNG state under prefixes).
  cvtocc::write_text_atomically(root / "safetensors_fuzzer" / "weights.safetensors",
                                cvtocc::serialize_safetensors({{"img_backbone.conv1.weight", torch::randn({4, 3, 3, 3})},
                                                               {"img_backbone.bn1.running_var", torch::rand({4})},
                                                               {"img_backbone.bn1.num_batches_tracked", torch::tensor(3, torch::kInt64)}},
                                                              {{"format", "cvtocc-weights"}, {"config", "model: {}\n"}}));
  cvtocc::write_text_atomically(root / "safetensors_fuzzer" / "checkpoint.safetensors",
                                cvtocc::serialize_safetensors({{"head.weight", torch::randn({2, 2}, torch::kFloat64)},
                                                               {"optim/0/exp_avg", torch::zeros({2, 2}, torch::kFloat64)},
                                                               {"rng/torch", torch::randint(0, 255, {16}).to(torch::kUInt8)},
                                                               {"half", torch::randn({3}).to(torch::kFloat16)},
                                                               {"bf16", torch::randn({2}).to(torch::kBFloat16)}}));
  return 0;
}
