#include "cvtocc/train/checkpoint.h"

#include <set>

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
  nlohmann::json stream_progress = nlohmann::json::array();
  for (size_t k = 0; k < ckpt.streams.size(); ++k) {
    const auto& h = ckpt.streams[k];
    const std::string prefix = "streams/" + std::to_string(k) + "/";
    for (const auto& [list, member] : stream_lists()) {
      const auto& entries = h.*member;
      for (size_t i = 0; i < entries.size(); ++i) {
        tensors.emplace_back(prefix + list + "/" + std::to_string(i), entries[i].detach().to(torch::kCPU).contiguous());
      }
    }
    // Each BEV's age in frames (the time channel).
    if (!h.ages.empty()) tensors.emplace_back(prefix + "ages", torch::tensor(h.ages, torch::kInt64));
    stream_progress.push_back({{"scene", h.scene}, {"frame", h.frame_index}});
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
                                   {"streams", stream_progress}};
  save_safetensors(path, tensors,
                   {{"format", kCheckpointFormat},
                    {"version", std::to_string(kCheckpointVersion)},
                    {"progress", progress.dump()},
                    {"config", ckpt.config_yaml},
                    {"cvtocc_version", ckpt.cvtocc_version},
                    {"cvtocc_commit", ckpt.cvtocc_commit}});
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
    if (p.contains("streams")) {
      for (const auto& st : p.at("streams")) {
        SoloFusionHistory h;
        h.scene = st.at("scene").get<std::string>();
        h.frame_index = st.at("frame").get<int64_t>();
        c.streams.push_back(std::move(h));
      }
    } else if (!p.value("stream_scene", std::string()).empty()) {
      // One stream, as checkpoints before the streams wrote it (they wrote an empty scene for every other network).
      SoloFusionHistory h;
      h.scene = p.value("stream_scene", std::string());
      h.frame_index = p.value("stream_frame", int64_t{-1});
      c.streams.push_back(std::move(h));
    }
  } catch (const nlohmann::json::exception& e) {
    throw input_error(path.string(), ": malformed checkpoint progress: ", e.what());
  }
  c.config_yaml = get("config");
  c.cvtocc_version = get("cvtocc_version");
  if (const auto it = file.metadata.find("cvtocc_commit"); it != file.metadata.end()) c.cvtocc_commit = it->second;
  for (const auto& [name, t] : file.tensors) {
    if (name.rfind("optimizer/", 0) == 0) {
      c.optimizer.emplace_back(name, t);
    } else if (name == "rng/torch") {
      c.torch_rng = t;
    } else if (name == "rng/cuda") {
      c.cuda_rng = t;
    } else if (name.rfind("streams/", 0) == 0 || name.rfind("stream/", 0) == 0) {
      stream_entries.emplace_back(name, t);
    } else if (name.find('/') == std::string::npos) {
      c.model.emplace_back(name, t);
    } else {
      throw input_error(path.string(), ": unexpected tensor '", name, "' in a checkpoint");
    }
  }
  // streams/<k>/<list>/<i> and streams/<k>/ages (older checkpoints: stream/<list>/<i>, stream/ages for stream 0),
  // each list complete from 0 (the safetensors order is by name, so index them).
  std::set<std::string> read;  // the stream entries the lists took: any other is an error, not dropped
  for (size_t k = 0; k < c.streams.size(); ++k) {
    SoloFusionHistory& h = c.streams[k];
    const std::string base = "streams/" + std::to_string(k) + "/", legacy = "stream/";
    for (const auto& [list, member] : stream_lists()) {
      std::vector<torch::Tensor> entries;
      const std::string prefix = base + list + "/", old_prefix = legacy + list + "/";
      std::string shown = prefix;  // the prefix the file uses, for the message
      for (const auto& [name, t] : stream_entries) {
        const bool is_new = name.rfind(prefix, 0) == 0, is_old = k == 0 && name.rfind(old_prefix, 0) == 0;
        if (!is_new && !is_old) continue;
        const std::string rest = name.substr((is_new ? prefix : old_prefix).size());
        size_t used = 0;
        int64_t i = -1;
        try {
          i = std::stoll(rest, &used);
        } catch (const std::exception&) {
        }
        if (i < 0 || used != rest.size()) throw input_error(path.string(), ": malformed stream entry '", name, "'");
        if (entries.size() <= static_cast<size_t>(i)) entries.resize(static_cast<size_t>(i) + 1);
        entries[static_cast<size_t>(i)] = t;
        read.insert(name);
        if (is_old) shown = old_prefix;
      }
      for (size_t i = 0; i < entries.size(); ++i) {
        if (!entries[i].defined()) throw input_error(path.string(), ": stream entry ", shown, i, " is missing");
      }
      h.*member = std::move(entries);
    }
    for (const auto& [name, t] : stream_entries) {
      if (name != base + "ages" && !(k == 0 && name == legacy + "ages")) continue;
      if (t.dim() != 1 || t.scalar_type() != torch::kInt64) {
        throw input_error(path.string(), ": ", name, " must be a vector of int64, got ", t.sizes(), " ", t.scalar_type());
      }
      const auto a = t.contiguous();
      h.ages.assign(a.data_ptr<int64_t>(), a.data_ptr<int64_t>() + a.numel());
      read.insert(name);
    }
    if (h.bev_ego2global.size() != h.bevs.size() || h.stereo_ego2img.size() != h.stereo_features.size() ||
        h.stereo_ego2global.size() != h.stereo_features.size()) {
      throw input_error(path.string(), ": stream ", k, "'s history lists differ in length (", h.bevs.size(), " BEVs, ",
                        h.bev_ego2global.size(), " of their poses, ", h.stereo_features.size(), " stereo maps)");
    }
    if (!h.bevs.empty() && h.scene.empty()) throw input_error(path.string(), ": a stream history without its scene");
    if (h.ages.size() != h.bevs.size()) {
      throw input_error(path.string(), ": the stream history has ", h.bevs.size(), " BEVs and ", h.ages.size(),
                        " ages (a checkpoint written before the ages were kept cannot resume a SOLOFusion run: start "
                        "it again)");
    }
  }
  // A stream entry no list took (a stream the progress does not list, a malformed name) is not silently dropped.
  for (const auto& [name, t] : stream_entries) {
    if (!read.count(name)) {
      throw input_error(path.string(), ": unexpected stream entry '", name, "' (the progress lists ", c.streams.size(),
                        " streams)");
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
