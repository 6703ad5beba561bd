#include "cvtocc/train/checkpoint.h"

#include <nlohmann/json.hpp>

#include "cvtocc/core/error.h"
#include "cvtocc/data/safetensors.h"

namespace cvtocc {

void save_checkpoint(const std::filesystem::path& path, const Checkpoint& ckpt) {
  NamedTensors tensors;
  for (const auto& [name, t] : ckpt.model) tensors.emplace_back(name, t.detach().contiguous());
  for (const auto& [name, t] : ckpt.optimizer) tensors.emplace_back(name, t.detach().contiguous());
  if (ckpt.torch_rng.defined()) tensors.emplace_back("rng/torch", ckpt.torch_rng.contiguous());
  if (ckpt.cuda_rng.defined()) tensors.emplace_back("rng/cuda", ckpt.cuda_rng.contiguous());
  const nlohmann::json progress = {{"step", ckpt.progress.step},
                                   {"epoch", ckpt.progress.epoch},
                                   {"epoch_position", ckpt.progress.epoch_position},
                                   {"nonfinite_steps", ckpt.progress.nonfinite_steps},
                                   {"seed", ckpt.progress.seed},
                                   {"batch", ckpt.progress.batch}};
  save_safetensors(path, tensors,
                   {{"format", kCheckpointFormat},
                    {"version", std::to_string(kCheckpointVersion)},
                    {"progress", progress.dump()},
                    {"config", ckpt.config_yaml},
                    {"cvtocc_version", ckpt.cvtocc_version}});
}

Checkpoint load_checkpoint(const std::filesystem::path& path) {
  const auto file = load_safetensors(path);
  const auto get = [&](const std::string& key) {
    const auto it = file.metadata.find(key);
    if (it == file.metadata.end()) {
      throw input_error(path.string(), ": not a cvtocc training checkpoint (no '", key, "' in its metadata)");
    }
    return it->second;
  };
  if (get("format") != kCheckpointFormat) {
    throw input_error(path.string(), ": not a cvtocc training checkpoint (format '", get("format"), "')");
  }
  if (get("version") != std::to_string(kCheckpointVersion)) {
    throw input_error(path.string(), ": checkpoint version ", get("version"), " is not supported (expected ",
                      kCheckpointVersion, ")");
  }
  Checkpoint c;
  try {
    const auto p = nlohmann::json::parse(get("progress"));
    c.progress.step = p.at("step").get<int64_t>();
    c.progress.epoch = p.at("epoch").get<int64_t>();
    c.progress.epoch_position = p.at("epoch_position").get<int64_t>();
    c.progress.nonfinite_steps = p.at("nonfinite_steps").get<int64_t>();
    c.progress.seed = p.at("seed").get<uint64_t>();
    c.progress.batch = p.value("batch", int64_t{1});  // checkpoints before data parallelism: one sample a step
  } catch (const nlohmann::json::exception& e) {
    throw input_error(path.string(), ": malformed checkpoint progress: ", e.what());
  }
  c.config_yaml = get("config");
  c.cvtocc_version = get("cvtocc_version");
  for (const auto& [name, t] : file.tensors) {
    if (name.rfind("optimizer/", 0) == 0) {
      c.optimizer.emplace_back(name, t);
    } else if (name == "rng/torch") {
      c.torch_rng = t;
    } else if (name == "rng/cuda") {
      c.cuda_rng = t;
    } else if (name.find('/') == std::string::npos) {
      c.model.emplace_back(name, t);
    } else {
      throw input_error(path.string(), ": unexpected tensor '", name, "' in a checkpoint");
    }
  }
  return c;
}

std::string checkpoint_config_yaml(const std::filesystem::path& path) {
  const auto file = load_safetensors(path);
  const auto it = file.metadata.find("config");
  return it == file.metadata.end() ? std::string() : it->second;
}

}  // namespace cvtocc
