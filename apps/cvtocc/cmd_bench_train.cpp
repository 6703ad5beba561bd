// cvtocc bench train: steps per second of the training step and where each step's time goes (data wait, history
// pass, forward + loss, backward, optimizer), optionally with the per-op profile. The step is the trainer's own
// (training_step), on a dataset folder or on a small synthetic one made for the run.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "cli_common.h"
#include "cvtocc/core/device.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/op_profile.h"
#include "cvtocc/core/prefetch.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/data/sample_loader.h"
#include "cvtocc/synth/synthetic_dataset.h"
#include "cvtocc/train/adamw.h"
#include "cvtocc/train/training_step.h"

namespace cvtocc::cli {

namespace {

namespace fs = std::filesystem;

constexpr int kProfiledSteps = 4;

struct SplitSums {
  int64_t steps = 0;
  double data = 0, history = 0, forward = 0, backward = 0, communication = 0, optimizer = 0, step = 0;
  void add(double d, const StepSplit& s, double total) {
    ++steps;
    data += d;
    history += s.history;
    forward += s.forward;
    backward += s.backward;
    communication += s.communication;
    optimizer += s.optimizer;
    step += total;
  }
  nlohmann::json mean_json() const {
    const double n = static_cast<double>(std::max<int64_t>(steps, 1));
    return {{"steps", steps},          {"step", step / n},         {"data", data / n},
            {"history", history / n},  {"forward", forward / n},   {"backward", backward / n},
            {"communication", communication / n}, {"optimizer", optimizer / n}};
  }
};

// A temporary synthetic dataset, removed when the bench ends.
class ScratchDataset {
 public:
  ScratchDataset(const std::string& preset, int scenes, int frames, uint64_t seed) {
    synth::SynthOptions o;
    o.preset = synth::synth_preset(preset);
    o.scenes = scenes;
    o.frames = frames;
    o.val_scenes = 1;
    o.seed = seed;
    o.out = fs::temp_directory_path() / ("cvtocc-bench-train-" + std::to_string(::getpid()));
    o.overwrite = true;
    synth::generate_synthetic_dataset(o);
    path_ = o.out;
  }
  ~ScratchDataset() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

}  // namespace

void add_bench_train_command(CLI::App* bench, const GlobalOptions& globals) {
  struct Options {
    ConfigOptions config;
    std::string data;
    std::string preset = "tiny";
    int steps = 12;
    int warmup = 2;
    int profile = 0;
    bool profile_shapes = false;
    bool compare = false;
    int frames = 24;
    std::string json;
    RankOptions ranks;
    bool overlap = true;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = bench->add_subcommand(
      "train", "steps/s of the training step and its split (data, history, forward, backward, optimizer)");
  opts->config.add_to(cmd, true);
  cmd->add_option("-d,--data", opts->data,
                  "dataset folder; default: a synthetic one of 3 scenes (2 train) of --frames frames, made for the run");
  cmd->add_option("--preset", opts->preset, "synthetic preset of the generated dataset; default: tiny")
      ->check(CLI::IsMember({"tiny", "experiment", "parallax", "waymo", "nuscenes"}));
  cmd->add_option("--steps", opts->steps, "timed steps after the warm-up; default: 12")->check(positive());
  cmd->add_option("--warmup", opts->warmup, "untimed steps first; default: 2")->check(non_negative());
  cmd->add_option("--profile", opts->profile,
                  "then profile 4 more (untimed) steps per op and print the N largest ops by self time; default: 0 (off)")
      ->check(non_negative());
  cmd->add_flag("--profile-shapes", opts->profile_shapes, "--profile: tell ops apart by their input shapes too");
  cmd->add_flag("--compare", opts->compare,
                "also train a second network with the fast paths off (the plain paths they replace, in float32 "
                "whatever train.precision says), the two taking turns on every sample, and report the ratio; "
                "default: fast paths only");
  cmd->add_option("--frames", opts->frames, "frames per scene of the generated dataset; default: 24")
      ->check(CLI::Range(4, 1000));
  cmd->add_option("--json", opts->json, "also write the figures as JSON to this file; default: none");
  opts->ranks.add_to(cmd, "time the step");
  cmd->add_flag("!--no-overlap", opts->overlap,
                "with --nproc: all-reduce the gradients after the backward instead of during it; default: during");
  cmd->callback([opts, &globals]() {
    RankSetup ranks = setup_ranks(globals, opts->ranks, "bench train");
    if (ranks.launcher) return;  // rank 0 printed the figures
    if (ranks.comm && opts->compare) throw usage_error("bench train: --compare runs in one process (no --nproc)");
    Communicator solo;
    Communicator& comm = ranks.comm ? *ranks.comm : solo;
    const c10::Device device = ranks.device;
    const ExperimentConfig cfg = opts->config.resolve();
    if (ranks.comm && cfg.model.type == ModelType::SoloFusion) {
      throw usage_error("bench train: SOLOFusion is measured in one process (no --nproc; train runs its streams ",
                        "across ranks)");
    }
    std::unique_ptr<ScratchDataset> scratch;
    fs::path data = opts->data;
    if (data.empty()) {
      scratch = std::make_unique<ScratchDataset>(opts->preset, 3, opts->frames, globals.seed);
      data = scratch->path();
    }
    const auto manifest = std::make_shared<const Manifest>(load_manifest(data));
    validate_against_dataset(cfg, *manifest);
    SampleLoader loader(manifest, cfg.train.split, cfg.data, SampleMode::Train, globals.seed);
    loader.set_queue_labels(cfg.model.fusion.history_source == HistorySource::OracleLabels);
    if (loader.size() == 0) throw input_error(data.string(), ": split '", cfg.train.split, "' has no frames");
    OccupancyLossConfig loss_cfg = cfg.loss;  // the class weights as the trainer fits them
    if (loss_cfg.class_weight_power > 0) loss_cfg.class_weights = resolved_class_weights(cfg, *manifest);

    using Clock = std::chrono::steady_clock;
    struct Measured {
      std::map<int64_t, SplitSums> by_history;  // timed steps by the number of history BEVs they fused
      SplitSums all;
      std::vector<OpTime> ops;
      std::vector<double> step_seconds;  // each timed step, in order
      int64_t peak = 0;  // process peak RSS (VmHWM) at the end of the timed steps
    };
    // Each mode trains its own network and optimizer from the same seed on the same samples. With --compare the
    // two modes take turns on every sample (plain first on even steps, fast first on odd ones), so that the
    // machine's drift and the order bias fall on both alike.
    struct Mode {
      OccupancyModel net;
      std::unique_ptr<AdamW> optimizer;
      std::vector<std::unique_ptr<StreamState>> streams;  // a network that trains by streaming: one per stream
      TrainingPrecision precision = TrainingPrecision::Float32;
      Measured m;
    };
    const auto make_mode = [&](bool fast_paths) {
      auto mode = std::make_unique<Mode>();
      torch::manual_seed(globals.seed);
      mode->net = make_occupancy_model(cfg.model, cfg.grid);
      for (int64_t k = 0; k < cfg.data.temporal.streams; ++k) mode->streams.push_back(mode->net->new_stream({}));
      mode->net->reset_parameters();
      mode->net->set_fast_paths(fast_paths);
      mode->net->to(device);  // training_step moves each sample there
      mode->optimizer = std::make_unique<AdamW>(parameter_groups(*mode->net, cfg.train.optimizer.backbone_lr_mult),
                                                cfg.train.optimizer);
      mode->optimizer->set_fused(fast_paths);
      // The config's train.precision is the fast mode's; the plain paths are float32 (the reference they keep).
      mode->precision = fast_paths ? cfg.train.precision : TrainingPrecision::Float32;
      return mode;
    };
    std::unique_ptr<Mode> plain_mode = opts->compare ? make_mode(false) : nullptr;
    std::unique_ptr<Mode> fast_mode = make_mode(true);
    // Warm-up, timed steps, then (with --profile, fast paths only) kProfiledSteps more under the profiler:
    // recording every op slows the memory-bound ones, so the timed steps run without it.
    const int profiled = opts->profile > 0 ? kProfiledSteps : 0;
    const int total = opts->warmup + opts->steps + profiled;
    OpProfiler profiler;
    reset_peak_rss();  // the steps' peak, with the dataset made and the networks built
    // With ranks, rank r takes every world-th sample from position r (as the trainer's batch of one per rank),
    // and each step all-reduces the gradients as training does.
    GradientAllReduce gradients(fast_mode->optimizer->parameters());
    if (opts->overlap) gradients.enable_overlap(comm, "the gradient all-reduce");
    StepSync sync;
    sync.comm = &comm;
    sync.gradients = comm.size() > 1 ? &gradients : nullptr;
    sync.global_samples = comm.size();
    int64_t epoch_index = 0;
    // The trainer's sharding of each epoch: one sample per rank and step.
    const int64_t steps_per_epoch = loader.size() / comm.size();
    if (steps_per_epoch == 0) {
      throw usage_error("bench train --nproc ", comm.size(), ": the split has fewer samples than ranks");
    }
    const auto shard_of = [&](int64_t e) {
      return rank_epoch_samples(loader, e, 0, steps_per_epoch, 1, comm.rank(), comm.size());
    };
    auto epoch = shard_of(epoch_index);
    for (int i = 0; i < total; ++i) {
      const bool timed = i >= opts->warmup && i < opts->warmup + opts->steps;
      if (profiled > 0 && i == opts->warmup + opts->steps) {
        fast_mode->m.peak = peak_rss_bytes();  // before the profiler's own memory
        profiler.start(opts->profile_shapes);
      }
      const auto t0 = Clock::now();
      auto sample = epoch->next();
      if (!sample) {
        epoch = shard_of(++epoch_index);
        sample = epoch->next();
      }
      const double data_seconds = seconds_since(t0);
      if (!sample->semantics.defined()) throw input_error(data.string(), ": a training frame has no label file");
      std::vector<Mode*> order{fast_mode.get()};
      if (plain_mode && i < opts->warmup + opts->steps) {
        order = i % 2 == 0 ? std::vector<Mode*>{plain_mode.get(), fast_mode.get()}
                           : std::vector<Mode*>{fast_mode.get(), plain_mode.get()};
      }
      for (Mode* mode : order) {
        const auto s0 = Clock::now();
        const double comm_before = comm.communication_seconds();
        StepSync mode_sync = sync;
        for (const auto& st : mode->streams) mode_sync.streams.push_back(st.get());
        // The trainer's own step on a rank: its per-rank dropout stream, rank 0's buffers, training_step.
        StepOutcome step = rank_training_step(*mode->net, *mode->optimizer, loss_cfg,
                                              std::vector<const Sample*>{&*sample}, cfg.train.optimizer.lr,
                                              cfg.train.optimizer.grad_clip, mode_sync, globals.seed, i,
                                              mode->precision);
        step.seconds.communication = comm.communication_seconds() - comm_before;  // the buffers' broadcast too
        const double compute_seconds = seconds_since(s0);
        if (timed) {
          mode->m.by_history[step.history_frames].add(data_seconds, step.seconds, data_seconds + compute_seconds);
          mode->m.all.add(data_seconds, step.seconds, data_seconds + compute_seconds);
          mode->m.step_seconds.push_back(compute_seconds);  // the per-sample ratios leave the shared data wait out
        }
      }
    }
    if (profiled > 0) {
      fast_mode->m.ops = profiler.stop();
    } else {
      fast_mode->m.peak = peak_rss_bytes();
    }
    std::optional<Measured> plain;
    if (plain_mode) plain = plain_mode->m;
    const Measured& fast = fast_mode->m;
    const auto& ops = fast.ops;
    const auto& by_history = fast.by_history;
    const auto& all = fast.all;
    const int64_t peak = fast.peak;

    if (!comm.is_root()) return;  // rank 0 reports its own steps
    const BuildInfo info = build_info();
    nlohmann::json j_ratio;
    std::printf("bench train --config %s: %d timed steps after %d warm-up, %lld cameras x %lldx%lld, %s, %s; "
                "%d threads, on %s%s\n",
                opts->config.file.c_str(), opts->steps, opts->warmup, (long long)cfg.model.num_cameras,
                (long long)cfg.model.input_size[0], (long long)cfg.model.input_size[1],
                cfg.model.method().c_str(), training_precision_name(cfg.train.precision), info.threads,
                device_name(device).c_str(),
                comm.size() > 1 ? (", rank 0 of " + std::to_string(comm.size()) + " (" + comm.backend() +
                                   "), one sample per rank per step").c_str()
                                : "");
    std::printf("  %-22s %6s %8s %8s %8s %8s %8s %8s %8s %8s\n", "history BEVs", "steps", "step s", "steps/s", "data",
                "history", "forward", "backward", "comm", "optim");
    const auto row = [](const std::string& name, const SplitSums& s) {
      const double n = static_cast<double>(s.steps);
      std::printf("  %-22s %6lld %8.3f %8.2f %8.3f %8.3f %8.3f %8.3f %8.3f %8.3f\n", name.c_str(), (long long)s.steps,
                  s.step / n, n / s.step, s.data / n, s.history / n, s.forward / n, s.backward / n,
                  s.communication / n, s.optimizer / n);
    };
    for (const auto& [h, s] : by_history) row(std::to_string(h), s);
    row("all", all);
    if (plain) {
      row("all, plain paths", plain->all);
      // The per-sample ratios (both modes ran the same sample back to back): their mean and standard deviation.
      std::vector<double> ratios;
      for (size_t k = 0; k < fast.step_seconds.size() && k < plain->step_seconds.size(); ++k) {
        ratios.push_back(fast.step_seconds[k] / plain->step_seconds[k]);
      }
      double mean = 0, var = 0;
      for (double r : ratios) mean += r / static_cast<double>(ratios.size());
      for (double r : ratios) var += (r - mean) * (r - mean) / std::max<double>(1.0, static_cast<double>(ratios.size()) - 1);
      std::printf("  fast / plain step time: %.3f (all steps); per sample %.3f +- %.3f (mean +- sd of %zu)\n",
                  all.step / plain->all.step, mean, std::sqrt(var), ratios.size());
      j_ratio = {{"all_steps", all.step / plain->all.step}, {"per_sample_mean", mean}, {"per_sample_sd", std::sqrt(var)}};
    }
    if (comm.size() > 1) {
      std::printf("  communication: %.1f %% of the step waiting on collectives after the backward (the gradients' "
                  "and losses' all-reduce, the buffers' broadcast); %lld of %lld gradient buckets launched during "
                  "the backward at the last step; %.2f samples/s over %d ranks\n",
                  100.0 * all.communication / all.step, (long long)gradients.overlapped_buckets(),
                  (long long)gradients.buckets(), comm.size() * all.steps / all.step, comm.size());
    }
    std::printf("  peak memory: %.1f MiB (the process's peak RSS over the steps%s)\n",
                static_cast<double>(peak) / (1 << 20), plain ? ", both networks held" : "");
    nlohmann::json j = {{"bench", "train"},         {"config", opts->config.file}, {"threads", info.threads},
                        {"steps", opts->steps},     {"warmup", opts->warmup},      {"all", all.mean_json()},
                        {"precision", training_precision_name(cfg.train.precision)},
                        {"peak_bytes", peak},       {"cvtocc", info.version + " " + info.commit},
                        {"device", device_name(device)},
                        {"ranks", comm.size()},
                        {"communication_share", all.step > 0 ? all.communication / all.step : 0.0},
                        {"gradient_buckets", gradients.buckets()},
                        {"overlapped_buckets", gradients.overlapped_buckets()}};
    for (const auto& [h, s] : by_history) j["by_history_frames"][std::to_string(h)] = s.mean_json();
    if (plain) {
      j["plain_paths"] = plain->all.mean_json();
      j["fast_over_plain"] = j_ratio;
      for (const auto& [h, s] : plain->by_history) j["plain_paths_by_history_frames"][std::to_string(h)] = s.mean_json();
    }
    if (!ops.empty()) print_op_profile(ops, kProfiledSteps, opts->profile, "step", j);
    if (!opts->json.empty()) write_text_atomically(opts->json, j.dump(1) + "\n");
  });
}

}  // namespace cvtocc::cli
