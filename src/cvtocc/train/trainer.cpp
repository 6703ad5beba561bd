#include "cvtocc/train/trainer.h"

#include <algorithm>

#include <csignal>
#include <cstdio>
#include <fstream>
#include <optional>
#include <sstream>

#include <ATen/CPUGeneratorImpl.h>
#include <nlohmann/json.hpp>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/progress.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/data/safetensors.h"
#include "cvtocc/data/sample_loader.h"
#include "cvtocc/train/adamw.h"
#include "cvtocc/train/checkpoint.h"
#include "cvtocc/train/lr_schedule.h"
#include "cvtocc/train/training_step.h"

namespace cvtocc {

namespace fs = std::filesystem;

fs::path latest_checkpoint_path(const fs::path& work_dir) { return work_dir / "checkpoints" / "latest.safetensors"; }
fs::path final_weights_path(const fs::path& work_dir) { return work_dir / "model.safetensors"; }
fs::path train_log_path(const fs::path& work_dir) { return work_dir / "train.jsonl"; }

namespace {

torch::Tensor torch_rng_state() {
  auto gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(gen.mutex());
  return gen.get_state();
}

void set_torch_rng_state(const torch::Tensor& state) {
  auto gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(gen.mutex());
  gen.set_state(state);
}

// Keeps the log lines of steps <= `step` (the resumed checkpoint's), so that a resumed log reads as one run.
void truncate_log(const fs::path& log, int64_t step) {
  if (!fs::exists(log)) return;
  std::istringstream in(read_text_file(log));
  std::string line, kept;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    try {
      if (nlohmann::json::parse(line).at("step").get<int64_t>() > step) continue;
    } catch (const nlohmann::json::exception&) {
      continue;  // a line cut short by a crash
    }
    kept += line + "\n";
  }
  write_text_atomically(log, kept);
}

// The outputs of an earlier run in work_dir that a fresh run would replace (empty: none).
std::vector<fs::path> earlier_run_outputs(const fs::path& work_dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  if (fs::exists(work_dir / "model.safetensors", ec)) out.push_back(work_dir / "model.safetensors");
  if (fs::is_directory(work_dir / "checkpoints", ec)) {
    for (const auto& e : fs::directory_iterator(work_dir / "checkpoints", ec)) {
      if (e.path().extension() == ".safetensors") out.push_back(e.path());
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

TrainSummary train_model(const ExperimentConfig& cfg, const TrainOptions& opts) {
  // Nothing in work_dir is touched until every input has been read and checked: the checkpoint (for --resume),
  // the dataset, the class weights, and the checkpoint's weights and optimizer state against the model.
  const fs::path latest = latest_checkpoint_path(opts.work_dir);
  const fs::path log_path = train_log_path(opts.work_dir);
  std::optional<Checkpoint> resumed;
  const std::vector<fs::path> earlier = opts.resume ? std::vector<fs::path>() : earlier_run_outputs(opts.work_dir);
  if (opts.resume) {
    if (!fs::exists(latest)) throw input_error(latest.string(), ": --resume given but there is no checkpoint to resume");
    resumed = load_checkpoint(latest);
  } else if (!earlier.empty() && !opts.overwrite) {
    throw input_error(opts.work_dir.string(), ": holds an earlier training run (", earlier.front().filename().string(),
                      earlier.size() > 1 ? " and " + std::to_string(earlier.size() - 1) + " more" : std::string(),
                      "): pass --resume to continue it or --force to replace it");
  }
  // The seed fixes the model initialisation, the data order and the queue draws; a resumed run keeps its own.
  uint64_t seed = opts.seed;
  if (resumed && resumed->progress.seed != seed) {
    spdlog::warn("resuming with the checkpoint's seed {} (not --seed {}) so that the data order continues",
                 resumed->progress.seed, seed);
    seed = resumed->progress.seed;
  }
  const auto manifest = std::make_shared<const Manifest>(load_manifest(opts.data));
  validate_against_dataset(cfg, *manifest);
  SampleLoader loader(manifest, cfg.train.split, cfg.data, SampleMode::Train, seed);
  if (loader.size() == 0) {
    throw input_error(manifest->root.string(), ": split '", cfg.train.split, "' has no frames to train on");
  }
  // Class weights fitted to the train split (loss.class_weight_power), the same at every (re)start.
  OccupancyLossConfig loss_cfg = cfg.loss;
  std::optional<nlohmann::json> class_weights_json;  // written with the run's other outputs, below
  if (loss_cfg.class_weight_power > 0) {
    std::vector<int64_t> class_counts;
    loss_cfg.class_weights = resolved_class_weights(cfg, *manifest, &class_counts);
    class_weights_json = nlohmann::json{{"power", loss_cfg.class_weight_power}, {"class_counts", class_counts},
                                        {"class_weights", loss_cfg.class_weights}, {"classes", manifest->classes}};
    spdlog::info("class weights fitted to split '{}' (power {}): {}", cfg.train.split, loss_cfg.class_weight_power,
                 fmt::format("{:.3f}", fmt::join(loss_cfg.class_weights, ", ")));
  }
  const int64_t iters_per_epoch =
      cfg.train.epoch_length > 0 ? std::min(cfg.train.epoch_length, loader.size()) : loader.size();
  int64_t total_steps = cfg.train.epochs * iters_per_epoch;
  if (cfg.train.max_iters > 0) total_steps = std::min(total_steps, cfg.train.max_iters);

  const std::string config_yaml = experiment_config_yaml(cfg);

  torch::manual_seed(seed);
  OccupancyNetwork net(cfg.model, cfg.grid);
  net->reset_parameters();
  AdamW optimizer(parameter_groups(*net, cfg.train.optimizer.backbone_lr_mult), cfg.train.optimizer);
  const LrSchedule schedule(cfg.train.schedule, cfg.train.optimizer.lr, cfg.train.epochs, iters_per_epoch);

  TrainingProgress progress;
  progress.seed = seed;
  if (resumed) {
    auto& ckpt = *resumed;
    if (ckpt.config_yaml != config_yaml) {
      spdlog::warn("resuming {} with a config that differs from the one it was written with", latest.string());
    }
    load_state_dict_strict(*net, ckpt.model, latest.string());
    optimizer.load_state(ckpt.optimizer, latest.string());
    if (ckpt.torch_rng.defined()) set_torch_rng_state(ckpt.torch_rng);
    progress = ckpt.progress;
    resumed.reset();  // free the checkpoint's copy of the weights
  }

  // Every input is good: the run's outputs may now be written.
  if (!opts.resume) {
    // A fresh run starts from an empty slate: no earlier weights, checkpoints or log (--force; refused above).
    for (const auto& f : earlier) fs::remove(f);
    if (fs::exists(log_path)) fs::remove(log_path);
    if (!class_weights_json && fs::exists(opts.work_dir / "class_weights.json")) {
      fs::remove(opts.work_dir / "class_weights.json");  // an earlier run's, which this run does not use
    }
  }
  fs::create_directories(opts.work_dir / "checkpoints");
  if (class_weights_json) write_text_atomically(opts.work_dir / "class_weights.json", class_weights_json->dump(2) + "\n");
  write_text_atomically(opts.work_dir / "config.yaml", config_yaml);
  if (opts.resume) {
    truncate_log(log_path, progress.step);
    spdlog::info("resumed {} at step {} (epoch {}, position {})", latest.string(), progress.step, progress.epoch + 1,
                 progress.epoch_position);
  }

  const auto save = [&](const fs::path& path) {
    Checkpoint c;
    c.model = state_dict(*net);
    c.optimizer = optimizer.state();
    c.torch_rng = torch_rng_state();
    c.progress = progress;
    c.config_yaml = config_yaml;
    c.cvtocc_version = build_info().version;
    save_checkpoint(path, c);
  };

  spdlog::info("training {} steps ({} epochs of {} samples{}) from step {}, {} trainable parameters", total_steps,
               cfg.train.epochs, iters_per_epoch,
               cfg.train.max_iters > 0 ? ", capped by train.max_iters" : "", progress.step,
               [&] {
                 int64_t n = 0;
                 for (const auto& p : optimizer.parameters()) n += p.numel();
                 return n;
               }());
  std::ofstream log(log_path, std::ios::app);
  if (!log) throw input_error(log_path.string(), ": cannot open the training log for writing");

  TrainSummary summary;
  const auto run_start = std::chrono::steady_clock::now();
  ProgressBar bar("train", total_steps - progress.step, "step", opts.progress_bar ? nullptr : stderr);
  bool done = progress.step >= total_steps;
  while (!done && progress.epoch < cfg.train.epochs) {
    auto epoch = loader.epoch(progress.epoch, progress.epoch_position);
    for (int64_t pos = progress.epoch_position; pos < iters_per_epoch; ++pos) {
      const auto step_start = std::chrono::steady_clock::now();
      auto since = [](std::chrono::steady_clock::time_point t) {
        return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
      };
      auto sample = epoch.next();
      const double data_seconds = since(step_start);
      CVTOCC_INTERNAL_CHECK(sample.has_value(), "the loader ended before its epoch");
      if (!sample->semantics.defined()) {
        throw input_error(manifest->root.string(), ": training frame ", sample->frame_indices.back(), " of scene '",
                          sample->scenes.back(), "' has no label file");
      }
      const double lr = schedule.lr(progress.step);
      const StepOutcome step = training_step(*net, optimizer, loss_cfg, *sample, lr, cfg.train.optimizer.grad_clip);
      const StepResult& result = step.update;
      const double loss_value = step.loss;
      ++progress.step;
      progress.epoch_position = pos + 1;
      if (!result.applied) {
        ++progress.nonfinite_steps;
        ++summary.skipped_steps;
        spdlog::warn("step {}: {} ({}); step skipped ({} so far, at most {})", progress.step, result.skipped_because,
                     loss_value, progress.nonfinite_steps, cfg.train.max_nonfinite_steps);
      }
      const double step_seconds = since(step_start);
      nlohmann::json line = {{"step", progress.step},
                             {"epoch", progress.epoch + 1},
                             {"iter", pos},
                             {"lr", lr},
                             {"loss", loss_value},
                             {"grad_norm", result.grad_norm},
                             {"skipped", !result.applied},
                             {"history_frames", step.history_frames},
                             {"scene", sample->scenes.back()},
                             {"frame", sample->frame_indices.back()},
                             {"step_seconds", step_seconds},
                             {"split_seconds",
                              {{"data", data_seconds},
                               {"history", step.seconds.history},
                               {"forward", step.seconds.forward},
                               {"backward", step.seconds.backward},
                               {"optimizer", step.seconds.optimizer}}},
                             {"elapsed_seconds",
                              std::chrono::duration<double>(std::chrono::steady_clock::now() - run_start).count()},
                             {"peak_rss_mib", static_cast<double>(peak_rss_bytes()) / (1 << 20)}};
      for (const auto& [name, value] : step.terms) line[name] = value;
      log << line.dump() << "\n" << std::flush;
      summary.last_loss = loss_value;
      bar.set_postfix(fmt::format("loss {:.4f} lr {:.2e}", loss_value, lr));
      bar.advance();

      if (progress.nonfinite_steps > cfg.train.max_nonfinite_steps) {
        save(latest);
        throw input_error("training stopped: ", progress.nonfinite_steps,
                          " non-finite steps exceed train.max_nonfinite_steps = ", cfg.train.max_nonfinite_steps,
                          " (last checkpoint: ", latest.string(), ")");
      }
      done = progress.step >= total_steps;
      const bool epoch_end = pos + 1 == iters_per_epoch;
      if (epoch_end) {
        ++progress.epoch;
        progress.epoch_position = 0;
        const auto epoch_path = opts.work_dir / "checkpoints" / fmt::format("epoch_{:03d}.safetensors", progress.epoch);
        // latest first (what --resume reads), then the epoch's copy of the same file: a kill between the two
        // leaves a resumable folder.
        save(latest);
        write_atomically(epoch_path, [&](const fs::path& tmp) {
          fs::copy_file(latest, tmp, fs::copy_options::overwrite_existing);
        });
      } else if (done || (cfg.train.checkpoint_interval > 0 && progress.step % cfg.train.checkpoint_interval == 0)) {
        save(latest);
      }
      if (opts.abort_after_step > 0 && progress.step == opts.abort_after_step) {
        log.close();
        std::fflush(nullptr);
        std::raise(SIGKILL);
      }
      ++summary.steps_this_run;
      if (done) break;
    }
  }
  bar.finish();
  const auto weights = final_weights_path(opts.work_dir);
  save_safetensors(weights, state_dict(*net), {{"format", "cvtocc-weights"}, {"config", config_yaml}});
  summary.steps = progress.step;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - run_start).count();
  summary.peak_rss_bytes = peak_rss_bytes();
  summary.weights = weights;
  return summary;
}

}  // namespace cvtocc
