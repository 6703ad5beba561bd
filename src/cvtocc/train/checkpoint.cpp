#include "cvtocc/train/checkpoint.h"

#include <nlohmann/json.hpp>

#include "cvtocc/core/error.h"
#include "cvtocc/data/safetensors.h"

namespace cvtocc {

namespace {
// The history's lists under stream/<list>/<i> (newest first).
using HistoryList = std::vector<torch::Tensor> SoloFusionHistory::*;
const std::vector<std::pair<const char*, HistoryList>>& stream_lists() {
  static const std::vector<std::pair<const char*, HistoryList>> lists{
      {"bevs", &SoloFusionHistory::bevs},
      {"bev_ego2global", &SoloFusionHistory::bev_ego2global},
      {"stereo_features", &SoloFusionHistory::stereo_features},
      {"stereo_ego2img", &SoloFusionHistory::stereo_ego2img},
      {"stereo_ego2global", &SoloFusionHistory::stereo_ego2global}};
  return lists;
}
}  // namespace

void save_checkpoint(const std::filesystem::path& path, const Checkpoint& ckpt) {
  NamedTensors tensors;
  for (const auto& [list, member] : stream_lists()) {
    const auto& entries = ckpt.stream.*member;
    for (size_t i = 0; i < entries.size(); ++i) {
      tensors.emplace_back("stream/" + std::string(list) + "/" + std::to_string(i),
                           entries[i].detach().to(torch::kCPU).contiguous());
    }
  }
  if (!ckpt.stream.ages.empty()) {  // each BEV's age in frames (the time channel)
    tensors.emplace_back("stream/ages", torch::tensor(ckpt.stream.ages, torch::kInt64));
  }
  for (const auto& [name, t] : ckpt.model) tensors.emplace_back(name, t.detach().contiguous());
  for (const auto& [name, t] : ckpt.optimizer) tensors.emplace_back(name, t.detach().contiguous());
  if (ckpt.torch_rng.defined()) tensors.emplace_back("rng/torch", ckpt.torch_rng.contiguous());
  if (ckpt.cuda_rng.defined()) tensors.emplace_back("rng/cuda", ckpt.cuda_rng.contiguous());
  const nlohmann::json progress = {{"step", ckpt.progress.step},
                                   {"epoch", ckpt.progress.epoch},
                                   {"epoch_position", ckpt.progress.epoch_position},
                                   {"nonfinite_steps", ckpt.progress.nonfinite_steps},
                                   {"seed", ckpt.progress.seed},
                                   {"batch", ckpt.progress.batch},
                                   {"stream_scene", ckpt.stream.scene},
                                   {"stream_frame", ckpt.stream.frame_index}};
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
  NamedTensors stream_entries;
  try {
    const auto p = nlohmann::json::parse(get("progress"));
    c.progress.step = p.at("step").get<int64_t>();
    c.progress.epoch = p.at("epoch").get<int64_t>();
    c.progress.epoch_position = p.at("epoch_position").get<int64_t>();
    c.progress.nonfinite_steps = p.at("nonfinite_steps").get<int64_t>();
    c.progress.seed = p.at("seed").get<uint64_t>();
    c.progress.batch = p.value("batch", int64_t{1});  // checkpoints before data parallelism: one sample a step
    c.stream.scene = p.value("stream_scene", std::string());
    c.stream.frame_index = p.value("stream_frame", int64_t{-1});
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
    } else if (name == "stream/ages") {
      if (t.dim() != 1 || t.scalar_type() != torch::kInt64) {
        throw input_error(path.string(), ": stream/ages must be a vector of int64, got ", t.sizes(), " ", t.scalar_type());
      }
      const auto a = t.contiguous();
      c.stream.ages.assign(a.data_ptr<int64_t>(), a.data_ptr<int64_t>() + a.numel());
    } else if (name.rfind("stream/", 0) == 0) {
      stream_entries.emplace_back(name, t);
    } else if (name.find('/') == std::string::npos) {
      c.model.emplace_back(name, t);
    } else {
      throw input_error(path.string(), ": unexpected tensor '", name, "' in a checkpoint");
    }
  }
  // stream/<list>/<i>: each list complete from 0 (the safetensors order is by name, so index them).
  for (const auto& [list, member] : stream_lists()) {
    const std::string prefix = "stream/" + std::string(list) + "/";
    std::vector<torch::Tensor> entries;
    for (const auto& [name, t] : stream_entries) {
      if (name.rfind(prefix, 0) != 0) continue;
      size_t used = 0;
      int64_t i = -1;
      try {
        i = std::stoll(name.substr(prefix.size()), &used);
      } catch (const std::exception&) {
      }
      if (i < 0 || used != name.size() - prefix.size()) {
        throw input_error(path.string(), ": malformed stream entry '", name, "'");
      }
      if (entries.size() <= static_cast<size_t>(i)) entries.resize(static_cast<size_t>(i) + 1);
      entries[static_cast<size_t>(i)] = t;
    }
    for (size_t i = 0; i < entries.size(); ++i) {
      if (!entries[i].defined()) throw input_error(path.string(), ": stream entry ", prefix, i, " is missing");
    }
    c.stream.*member = std::move(entries);
  }
  const auto& st = c.stream;
  if (st.bev_ego2global.size() != st.bevs.size() || st.stereo_ego2img.size() != st.stereo_features.size() ||
      st.stereo_ego2global.size() != st.stereo_features.size()) {
    throw input_error(path.string(), ": the stream history's lists differ in length (", st.bevs.size(), " BEVs, ",
                      st.bev_ego2global.size(), " of their poses, ", st.stereo_features.size(), " stereo maps)");
  }
  if (!st.bevs.empty() && st.scene.empty()) throw input_error(path.string(), ": a stream history without its scene");
  if (st.ages.size() != st.bevs.size()) {
    throw input_error(path.string(), ": the stream history has ", st.bevs.size(), " BEVs and ", st.ages.size(),
                      " ages (a checkpoint written before the ages were kept cannot resume a SOLOFusion run: start it "
                      "again)");
  }
  return c;
}

std::string checkpoint_config_yaml(const std::filesystem::path& path) {
  const auto file = load_safetensors(path);
  const auto it = file.metadata.find("config");
  return it == file.metadata.end() ? std::string() : it->second;
}

}  // namespace cvtocc
