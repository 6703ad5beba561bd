#include "cvtocc/train/trainer.h"

#include <algorithm>

#include <cmath>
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
#include "cvtocc/core/device.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/folder_lock.h"
#include "cvtocc/core/prefetch.h"
#include "cvtocc/core/progress.h"
#include "cvtocc/core/random.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/core/stop_request.h"
#include "cvtocc/data/safetensors.h"
#include "cvtocc/data/sample_loader.h"
#include "cvtocc/distributed/data_parallel.h"
#include "cvtocc/models/solofusion_network.h"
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

// The default generator of a CUDA device (dropout on the device draws from it); undefined off CUDA.
torch::Tensor cuda_rng_state(const c10::Device& device) {
  if (!device.is_cuda()) return {};
  auto gen = at::globalContext().defaultGenerator(device);
  std::lock_guard<std::mutex> lock(gen.mutex());
  return gen.get_state();
}

void set_cuda_rng_state(const c10::Device& device, const torch::Tensor& state) {
  auto gen = at::globalContext().defaultGenerator(device);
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

// What a run starts from, read and checked before anything in the work folder is touched: the checkpoint of a
// resumed run, or the outputs of an earlier run that a fresh one replaces (--force), and the seed.
struct RunStart {
  std::optional<Checkpoint> resumed;
  std::vector<fs::path> earlier;
  uint64_t seed = 0;
};

RunStart check_work_folder(const TrainOptions& opts) {
  RunStart start;
  const fs::path latest = latest_checkpoint_path(opts.work_dir);
  if (opts.resume) {
    if (!fs::exists(latest)) throw input_error(latest.string(), ": --resume given but there is no checkpoint to resume");
    start.resumed = load_checkpoint(latest);
  } else {
    start.earlier = earlier_run_outputs(opts.work_dir);
    if (!start.earlier.empty() && !opts.overwrite) {
      throw input_error(opts.work_dir.string(), ": holds an earlier training run (",
                        start.earlier.front().filename().string(),
                        start.earlier.size() > 1 ? " and " + std::to_string(start.earlier.size() - 1) + " more"
                                                 : std::string(),
                        "): pass --resume to continue it or --force to replace it");
    }
  }
  // The seed fixes the model initialisation, the data order and the queue draws; a resumed run keeps its own.
  start.seed = opts.seed;
  if (start.resumed && start.resumed->progress.seed != start.seed) {
    spdlog::warn("resuming with the checkpoint's seed {} (not --seed {}) so that the data order continues",
                 start.resumed->progress.seed, start.seed);
    start.seed = start.resumed->progress.seed;
  }
  return start;
}

// Class weights fitted to the train split (loss.class_weight_power), the same at every (re)start: sets them in
// `loss` and returns the run's class_weights.json (none when the config gives its weights).
std::optional<nlohmann::json> fit_class_weights(const ExperimentConfig& cfg, const Manifest& manifest,
                                                OccupancyLossConfig& loss) {
  if (loss.class_weight_power <= 0) return std::nullopt;
  std::vector<int64_t> class_counts;
  loss.class_weights = resolved_class_weights(cfg, manifest, &class_counts);
  spdlog::info("class weights fitted to split '{}' (power {}): {}", cfg.train.split, loss.class_weight_power,
               fmt::format("{:.3f}", fmt::join(loss.class_weights, ", ")));
  return nlohmann::json{{"power", loss.class_weight_power}, {"class_counts", class_counts},
                        {"class_weights", loss.class_weights}, {"classes", manifest.classes}};
}

// The number of steps: epochs of train.epoch_length samples (all of the split by default), capped by max_iters.
struct StepBudget {
  int64_t batch = 1;            ///< samples per step, all ranks together
  int64_t iters_per_epoch = 0;  ///< steps per epoch
  int64_t total_steps = 0;
};

StepBudget step_budget(const TrainConfig& train, int64_t split_size, int64_t batch) {
  StepBudget b;
  b.batch = batch;
  const int64_t positions = train.epoch_length > 0 ? std::min(train.epoch_length, split_size) : split_size;
  b.iters_per_epoch = positions / batch;
  if (b.iters_per_epoch == 0) {
    throw usage_error("train: a step of ", batch, " samples (train.samples_per_step x the ranks) is more than the ",
                      positions, " positions of an epoch");
  }
  b.total_steps = train.epochs * b.iters_per_epoch;
  if (train.max_iters > 0) b.total_steps = std::min(b.total_steps, train.max_iters);
  return b;
}

// Weights, optimizer state, RNG and progress of a resumed run; frees the checkpoint's copy of the weights.
void restore_from_checkpoint(std::optional<Checkpoint>& resumed, OccupancyModelImpl& net, AdamW& optimizer,
                             TrainingProgress& progress, std::vector<SoloFusionHistory>& streams,
                             const std::string& config_yaml,
                             const fs::path& latest) {
  auto& ckpt = *resumed;
  if (ckpt.config_yaml != config_yaml) {
    spdlog::warn("resuming {} with a config that differs from the one it was written with", latest.string());
  }
  load_state_dict_strict(net, ckpt.model, latest.string());
  optimizer.load_state(ckpt.optimizer, latest.string());
  if (!ckpt.streams.empty() && ckpt.streams.size() != streams.size()) {
    throw input_error(latest.string(), ": written with ", ckpt.streams.size(), " streams, and this run has ",
                      streams.size(), " (data.temporal.streams)");
  }
  for (size_t k = 0; k < ckpt.streams.size(); ++k) {
    streams[k] = std::move(ckpt.streams[k]);
    for (auto& t : streams[k].bevs) t = t.to(net.device());
    for (auto& t : streams[k].stereo_features) t = t.to(net.device());
  }
  if (ckpt.torch_rng.defined()) set_torch_rng_state(ckpt.torch_rng);
  const auto device = net.device();
  if (device.is_cuda() && ckpt.cuda_rng.defined()) {
    set_cuda_rng_state(device, ckpt.cuda_rng);
  } else if (device.is_cuda() || ckpt.cuda_rng.defined()) {
    spdlog::warn("resuming {} on {}, a checkpoint written on {}: the device's random draws (dropout) continue from "
                 "the seed, not from the checkpoint, so the run is not bit-exact with an uninterrupted one",
                 latest.string(), device_name(device), ckpt.cuda_rng.defined() ? "CUDA" : "the CPU");
  }
  progress = ckpt.progress;
  resumed.reset();
}

// Every input is good: the run's outputs may now be written. A fresh run starts from an empty slate (no earlier
// weights, checkpoints or log); a resumed one keeps its log up to the checkpoint's step.
void prepare_work_folder(const TrainOptions& opts, const RunStart& start,
                         const std::optional<nlohmann::json>& class_weights, const std::string& config_yaml,
                         int64_t resumed_step) {
  const fs::path log_path = train_log_path(opts.work_dir);
  if (!opts.resume) {
    for (const auto& f : start.earlier) fs::remove(f);
    if (fs::exists(log_path)) fs::remove(log_path);
    if (!class_weights && fs::exists(opts.work_dir / "class_weights.json")) {
      fs::remove(opts.work_dir / "class_weights.json");  // an earlier run's, which this run does not use
    }
  }
  fs::create_directories(opts.work_dir / "checkpoints");
  if (class_weights) write_text_atomically(opts.work_dir / "class_weights.json", class_weights->dump(2) + "\n");
  write_text_atomically(opts.work_dir / "config.yaml", config_yaml);
  if (opts.resume) truncate_log(log_path, resumed_step);
}

// Writes the run's checkpoints: latest.safetensors every train.checkpoint_interval steps, at the last step and at
// every epoch end, when epoch_NNN.safetensors is also kept.
class CheckpointWriter {
 public:
  CheckpointWriter(OccupancyModelImpl& net, AdamW& optimizer, const TrainingProgress& progress,
                   const std::vector<SoloFusionHistory>& streams, const std::string& config_yaml,
                   const fs::path& work_dir,
                   int64_t interval)
      : net_(net), optimizer_(optimizer), progress_(progress), streams_(streams), config_yaml_(config_yaml),
        work_dir_(work_dir), latest_(latest_checkpoint_path(work_dir)), interval_(interval) {}

  const fs::path& latest() const { return latest_; }

  void save_latest() const {
    Checkpoint c;
    c.model = state_dict(net_);
    c.optimizer = optimizer_.state();
    c.torch_rng = torch_rng_state();
    c.cuda_rng = cuda_rng_state(net_.device());
    c.progress = progress_;
    c.streams = streams_;
    c.config_yaml = config_yaml_;
    c.cvtocc_version = build_info().version;
    c.cvtocc_commit = build_info().commit;
    save_checkpoint(latest_, c);
  }

  /// After the step that brought progress to its current state; whether it wrote latest.safetensors.
  bool after_step(bool epoch_end, bool last_step) const {
    if (epoch_end) {
      // latest first (what --resume reads), then the epoch's copy of the same file: a kill between the two
      // leaves a resumable folder.
      save_latest();
      const auto epoch_path = work_dir_ / "checkpoints" / fmt::format("epoch_{:03d}.safetensors", progress_.epoch);
      write_atomically(epoch_path, [&](const fs::path& tmp) {
        fs::copy_file(latest_, tmp, fs::copy_options::overwrite_existing);
      });
      return true;
    }
    if (last_step || (interval_ > 0 && progress_.step % interval_ == 0)) {
      save_latest();
      return true;
    }
    return false;
  }

 private:
  OccupancyModelImpl& net_;
  AdamW& optimizer_;
  const TrainingProgress& progress_;
  const std::vector<SoloFusionHistory>& streams_;
  const std::string& config_yaml_;
  fs::path work_dir_, latest_;
  int64_t interval_;
};

// The train.jsonl line of one step.
nlohmann::json step_log_line(const TrainingProgress& progress, int64_t pos, double lr, const StepOutcome& step,
                             const Sample& sample, double data_seconds, double step_seconds, double elapsed_seconds) {
  nlohmann::json line = {{"step", progress.step},
                         {"epoch", progress.epoch + 1},
                         {"iter", pos},
                         {"lr", lr},
                         {"loss", step.loss},
                         {"grad_norm", step.update.grad_norm},
                         {"skipped", !step.update.applied},
                         {"history_frames", step.history_frames},
                         {"scene", sample.scenes.back()},
                         {"frame", sample.frame_indices.back()},
                         {"stream", sample.stream},
                         {"device", device_name(step.device)},
                         {"step_seconds", step_seconds},
                         {"split_seconds",
                          {{"data", data_seconds},
                           {"history", step.seconds.history},
                           {"forward", step.seconds.forward},
                           {"backward", step.seconds.backward},
                           {"optimizer", step.seconds.optimizer}}},
                         {"elapsed_seconds", elapsed_seconds},
                         {"peak_rss_mib", static_cast<double>(peak_rss_bytes()) / (1 << 20)}};
  for (const auto& [name, value] : step.terms) line[name] = value;
  return line;
}

// Whether a stop was asked (stop_requested()) of this process or, in a data-parallel group, of any rank: every
// rank asks after the same step, so that all stop together.
bool stop_agreed(Communicator& comm) {
  const double mine = stop_requested() != 0 ? 1.0 : 0.0;
  if (comm.size() <= 1) return mine > 0;
  return comm.all_reduce_sum(std::vector<double>{mine}, "the stop request")[0] > 0;
}

// One training run, from its checked inputs to its final weights: the epochs, each a loop of steps over this
// rank's share of the epoch's order, each step the trainer's step (training_step.h) with its log line, checkpoint
// and stop request. train_model is its constructor and run().
class TrainingRun {
 public:
  TrainingRun(const ExperimentConfig& cfg, const TrainOptions& opts)
      : cfg_(cfg), opts_(opts), comm_(opts.comm ? *opts.comm : solo_), root_(comm_.is_root()) {
    // One writer per work folder (rank 0, which writes it): a second `train` into it, --force or not, is refused
    // while this one runs.
    if (root_) lock_.emplace(opts.work_dir, "train");
    // Nothing in work_dir is touched until every input has been read and checked: the checkpoint (for --resume),
    // the dataset, the class weights, and the checkpoint's weights and optimizer state against the model.
    start_ = check_work_folder(opts);
    manifest_ = std::make_shared<const Manifest>(load_manifest(opts.data));
    validate_against_dataset(cfg, *manifest_);
    loader_.emplace(manifest_, cfg.train.split, cfg.data, SampleMode::Train, start_.seed);
    loader_->set_queue_labels(cfg.model.fusion.history_source == HistorySource::OracleLabels);
    if (loader_->size() == 0) {
      throw input_error(manifest_->root.string(), ": split '", cfg.train.split, "' has no frames to train on");
    }
    loss_cfg_ = cfg.loss;
    class_weights_ = fit_class_weights(cfg, *manifest_, loss_cfg_);
    // (streaming goes with SOLOFusion, its steps with its streams: the config's own rules, checked where it is
    // loaded). Across ranks every rank holds every stream's history (share_stream_heads after each step), and a
    // step's frames, on all ranks together, must still be of distinct streams.
    if (streaming() && cfg.data.temporal.streams % (per_rank() * comm_.size()) != 0) {
      throw usage_error("train: a step of ", per_rank() * comm_.size(), " frames (train.samples_per_step ", per_rank(),
                        " x ", comm_.size(), " ranks) must divide data.temporal.streams (", cfg.data.temporal.streams,
                        "): a step takes one frame of each of that many streams");
    }
    if (streaming()) streams_.resize(static_cast<size_t>(cfg.data.temporal.streams));
    budget_ = step_budget(cfg.train, loader_->size(), per_rank() * comm_.size());
    config_yaml_ = experiment_config_yaml(cfg);

    torch::manual_seed(start_.seed);
    net_ = make_occupancy_model(cfg.model, cfg.grid);
    net_->reset_parameters();
    net_->to(opts.device);  // initialised on the CPU (the same weights on every device), then moved
    optimizer_.emplace(parameter_groups(*net_, cfg.train.optimizer.backbone_lr_mult), cfg.train.optimizer);
    schedule_.emplace(cfg.train.schedule, cfg.train.optimizer.lr, cfg.train.epochs, budget_.iters_per_epoch);
    progress_.seed = start_.seed;
    progress_.batch = budget_.batch;
    checkpoints_.emplace(*net_, *optimizer_, progress_, streams_, config_yaml_, opts.work_dir,
                         cfg.train.checkpoint_interval);
    if (start_.resumed) {
      restore_from_checkpoint(start_.resumed, *net_, *optimizer_, progress_, streams_, config_yaml_,
                              checkpoints_->latest());
    }
    if (progress_.batch != budget_.batch) {
      throw input_error(checkpoints_->latest().string(), ": written with steps of ", progress_.batch,
                        " samples, and this run's are ", budget_.batch, " (train.samples_per_step ", per_rank(), " x ",
                        comm_.size(), " ranks); resume with the batch it was written with (its steps, schedule and "
                        "epoch position are counted in it)");
    }
    // Every rank starts from rank 0's weights and buffers; every rank has read the checkpoint before rank 0 may
    // write the folder.
    broadcast_from_root(comm_, net_->parameters(), "the parameters' broadcast from rank 0");
    broadcast_from_root(comm_, net_->buffers(), "the buffers' broadcast from rank 0");
    comm_.barrier("the start of training");
  }

  TrainSummary run() {
    if (root_) prepare_work_folder(opts_, start_, class_weights_, config_yaml_, progress_.step);
    if (opts_.resume) {
      spdlog::info("resumed {} at step {} (epoch {}, position {})", checkpoints_->latest().string(), progress_.step,
                   progress_.epoch + 1, progress_.epoch_position);
    }
    int64_t trainable = 0;
    for (const auto& p : optimizer_->parameters()) trainable += p.numel();
    spdlog::info("training {} steps ({} epochs of {} steps{}{}) from step {}, {} trainable parameters, on {}{}",
                 budget_.total_steps, cfg_.train.epochs, budget_.iters_per_epoch,
                 budget_.batch > 1 ? fmt::format(" of {} samples", budget_.batch) : std::string(),
                 cfg_.train.max_iters > 0 ? ", capped by train.max_iters" : "", progress_.step, trainable,
                 device_name(opts_.device),
                 comm_.size() > 1 ? fmt::format(", rank {} of {} ({})", comm_.rank(), comm_.size(), comm_.backend())
                                  : std::string());
    const fs::path log_path = train_log_path(opts_.work_dir);
    if (root_) {
      log_.open(log_path, std::ios::app);
      if (!log_) throw input_error(log_path.string(), ": cannot open the training log for writing");
    }
    gradients_.emplace(optimizer_->parameters());
    gradients_->enable_overlap(comm_, "the gradient all-reduce");  // nothing in one process
    sync_.comm = &comm_;
    sync_.gradients = comm_.size() > 1 ? &*gradients_ : nullptr;
    sync_.global_samples = budget_.batch;
    sync_.streams.clear();
    if (streaming()) {
      for (auto& h : streams_) sync_.streams.push_back(&h);  // streams_ keeps its size from here on
    }

    run_start_ = std::chrono::steady_clock::now();
    bar_.emplace("train", budget_.total_steps - progress_.step, "step", opts_.progress_bar ? nullptr : stderr);
    done_ = progress_.step >= budget_.total_steps;
    while (!done_ && progress_.epoch < cfg_.train.epochs) run_epoch();
    bar_->finish();
    const auto weights = final_weights_path(opts_.work_dir);
    // Rank 0 writes the weights once every rank is through its last step (a rank that failed fails this too).
    comm_.barrier("the end of training");
    if (root_) save_safetensors(weights, state_dict(*net_),
                                {{"format", "cvtocc-weights"}, {"config", config_yaml_}, {"cvtocc_commit", build_info().commit}});
    summary_.steps = progress_.step;
    summary_.seconds = seconds_since(run_start_);
    summary_.peak_rss_bytes = peak_rss_bytes();
    summary_.weights = weights;
    return summary_;
  }

 private:
  int64_t per_rank() const { return cfg_.train.samples_per_step; }

  // Streaming across ranks: after step k every rank advances the histories of the streams the other ranks took
  // with the frames they computed (the newest entries of their histories, with the frames' poses, camera
  // matrices and indices, shared by two all-reduces), so that every rank holds every stream as one process
  // would, and rank 0's checkpoint carries them all. The step's positions k·B ... k·B + B − 1 are the streams
  // q mod K, rank r's the per_rank from k·B + r·per_rank (rank_epoch_positions).
  void share_stream_heads(int64_t k, const std::vector<Sample>& mine) {
    const auto& solofusion = dynamic_cast<const SoloFusionNetworkImpl&>(*net_);  // the one network that streams
    const auto& sf = cfg_.model.solofusion;
    const int64_t B = budget_.batch, K = static_cast<int64_t>(streams_.size()), N = cfg_.model.num_cameras;
    const int64_t C = sf.view_transformer.channels, Y = net_->grid().size_y(), X = net_->grid().size_x();
    const int64_t H = mine.front().image_height, W = mine.front().image_width, ds = sf.stereo.downsample;
    const bool stereo = sf.stereo.enabled;
    const int64_t bev_n = C * Y * X, stereo_n = stereo ? N * sf.stereo.channels * (H / ds) * (W / ds) : 0;
    const int64_t meta_n = 2 + 16 + N * 16;  // global frame, frame index, ego2global, ego2img
    const auto dev = net_->device();
    auto f32 = torch::zeros({B, bev_n + stereo_n}, torch::TensorOptions().dtype(torch::kFloat32).device(dev));
    // On the device, as the collective needs (NCCL takes no host tensors); the poses go back to the host below.
    auto f64 = torch::zeros({B, meta_n}, torch::TensorOptions().dtype(torch::kFloat64).device(dev));
    const int64_t first = comm_.rank() * per_rank();
    for (int64_t j = 0; j < per_rank(); ++j) {
      const Sample& s = mine[static_cast<size_t>(j)];
      const auto& h = streams_[static_cast<size_t>(s.stream)];
      const int64_t row = first + j;
      CVTOCC_INTERNAL_CHECK(s.stream == (k * B + row) % K, "share_stream_heads: sample of stream ", s.stream,
                            " at position ", k * B + row);
      f32[row].slice(0, 0, bev_n).copy_(h.bevs[0].reshape(-1));
      if (stereo) f32[row].slice(0, bev_n).copy_(h.stereo_features[0].reshape(-1));
      f64[row][0] = static_cast<double>(s.indices.back());
      f64[row][1] = static_cast<double>(s.frame_indices.back());
      f64[row].slice(0, 2, 18).copy_(h.bev_ego2global[0].reshape(-1));
      f64[row].slice(0, 18).copy_(s.ego2img[0].to(torch::kFloat64).reshape(-1));
    }
    std::vector<torch::Tensor> both{f32, f64};
    comm_.all_reduce_sum(both, "the streams' newest frames");
    const auto meta = both[1].to(torch::kCPU);  // one copy to the host, not one wait per value
    for (int64_t row = 0; row < B; ++row) {
      if (row >= first && row < first + per_rank()) continue;  // this rank's own: advanced by its step
      const int64_t stream = (k * B + row) % K;
      SoloFusionOutput frame;
      frame.bev = both[0][row].slice(0, 0, bev_n).reshape({1, C, Y, X}).clone();
      if (stereo) frame.stereo_features = both[0][row].slice(0, bev_n).reshape({N, sf.stereo.channels, H / ds, W / ds}).clone();
      const auto global = static_cast<int64_t>(std::llround(meta[row][0].item<double>()));
      const auto pose = meta[row].slice(0, 2, 18).reshape({4, 4}).clone();
      const auto ego2img = meta[row].slice(0, 18).reshape({N, 4, 4}).clone();
      auto& h = streams_[static_cast<size_t>(stream)];
      h = solofusion.advance(h, frame, ego2img, pose, loader_->index().scene(global).name,
                             static_cast<int64_t>(std::llround(meta[row][1].item<double>())));
    }
  }
  // Whether the network trains by streaming (SOLOFusion; the config ties the policy to the model type).
  bool streaming() const { return cfg_.data.temporal.policy == QueuePolicy::Streaming; }

  // The remaining steps of the current epoch: this rank's samples of them (rank_epoch_positions), prefetched.
  void run_epoch() {
    const int64_t first_step = progress_.epoch_position / budget_.batch;
    const auto fetch = rank_epoch_samples(*loader_, progress_.epoch, first_step, budget_.iters_per_epoch, per_rank(),
                                          comm_.rank(), comm_.size());
    for (int64_t k = first_step; k < budget_.iters_per_epoch && !done_; ++k) run_step(k, *fetch);
  }

  // Step k of the epoch: its samples, the trainer's step, the log line, the checkpoint, the stop request.
  void run_step(int64_t k, OrderedPrefetcher<Sample>& fetch) {
    const auto step_start = std::chrono::steady_clock::now();
    std::vector<Sample> samples;
    for (int64_t j = 0; j < per_rank(); ++j) {
      auto sample = fetch.next();
      CVTOCC_INTERNAL_CHECK(sample.has_value(), "the loader ended before its epoch");
      if (!sample->semantics.defined()) {
        throw input_error(manifest_->root.string(), ": training frame ", sample->frame_indices.back(), " of scene '",
                          sample->scenes.back(), "' has no label file");
      }
      samples.push_back(std::move(*sample));
    }
    const double data_seconds = seconds_since(step_start);
    std::vector<const Sample*> batch;
    for (const auto& smp : samples) batch.push_back(&smp);
    const double lr = schedule_->lr(progress_.step);
    // One process keeps its one generator, checkpointed; ranks draw by (seed, step, rank) (rank_training_step).
    const StepOutcome step = rank_training_step(*net_, *optimizer_, loss_cfg_, batch, lr,
                                                cfg_.train.optimizer.grad_clip, sync_, start_.seed, progress_.step,
                                                cfg_.train.precision);
    if (streaming() && comm_.size() > 1) share_stream_heads(k, samples);
    ++progress_.step;
    progress_.epoch_position = (k + 1) * budget_.batch;
    if (!step.update.applied) {
      ++progress_.nonfinite_steps;
      ++summary_.skipped_steps;
      spdlog::warn("step {}: {} ({}); step skipped ({} so far, at most {})", progress_.step,
                   step.update.skipped_because, step.loss, progress_.nonfinite_steps, cfg_.train.max_nonfinite_steps);
    }
    if (root_) {
      auto line = step_log_line(progress_, k, lr, step, samples.front(), data_seconds, seconds_since(step_start),
                                seconds_since(run_start_));
      if (comm_.size() > 1 || budget_.batch > 1) {
        line["ranks"] = comm_.size();
        line["samples"] = budget_.batch;
        line["split_seconds"]["communication"] = step.seconds.communication;
      }
      log_ << line.dump() << "\n" << std::flush;
    }
    summary_.last_loss = step.loss;
    bar_->set_postfix(fmt::format("loss {:.4f} lr {:.2e}", step.loss, lr));
    bar_->advance();

    if (progress_.nonfinite_steps > cfg_.train.max_nonfinite_steps) {
      if (root_) checkpoints_->save_latest();
      throw input_error("training stopped: ", progress_.nonfinite_steps,
                        " non-finite steps exceed train.max_nonfinite_steps = ", cfg_.train.max_nonfinite_steps,
                        " (last checkpoint: ", checkpoints_->latest().string(), ")");
    }
    done_ = progress_.step >= budget_.total_steps;
    const bool epoch_end = k + 1 == budget_.iters_per_epoch;
    if (epoch_end) {
      ++progress_.epoch;
      progress_.epoch_position = 0;
    }
    const bool saved = root_ && checkpoints_->after_step(epoch_end, done_);
    if (opts_.abort_after_step > 0 && progress_.step == opts_.abort_after_step && comm_.rank() == opts_.abort_rank) {
      if (log_.is_open()) log_.close();
      std::fflush(nullptr);
      std::raise(opts_.abort_signal);
    }
    ++summary_.steps_this_run;
    // A stop asked by a signal (core/stop_request.h), agreed by every rank after the same step: rank 0 saves the
    // checkpoint of this step and the run ends; --resume continues it exactly. After the last step the run just
    // finishes.
    if (!done_ && stop_agreed(comm_)) {
      if (root_ && !saved) checkpoints_->save_latest();
      // Every rank waits for rank 0's checkpoint: a launcher (torchrun, srun) that stops the others when one
      // exits would otherwise end rank 0 in the middle of writing it.
      comm_.barrier("the stop's checkpoint");
      bar_->finish();
      const int sig = stop_requested();
      const std::string why = sig != 0 ? signal_name(sig) : "a signal on another rank";
      spdlog::warn("stopping on {} after step {} of {}: checkpoint {} written", why, progress_.step,
                   budget_.total_steps, checkpoints_->latest().string());
      throw stopped_error(opts_.work_dir.string(), ": training stopped by ", why, " after step ", progress_.step,
                          " of ", budget_.total_steps, " (checkpoint ", checkpoints_->latest().string(),
                          "); train --resume continues it exactly");
    }
  }

  const ExperimentConfig& cfg_;
  const TrainOptions& opts_;
  Communicator solo_;  // one process is a world of one
  Communicator& comm_;
  const bool root_;
  std::optional<FolderLock> lock_;
  RunStart start_;
  std::shared_ptr<const Manifest> manifest_;
  std::optional<SampleLoader> loader_;
  OccupancyLossConfig loss_cfg_;
  std::optional<nlohmann::json> class_weights_;
  StepBudget budget_;
  std::string config_yaml_;
  OccupancyModel net_;
  std::optional<AdamW> optimizer_;
  std::optional<LrSchedule> schedule_;
  TrainingProgress progress_;
  // The streams' states of the network that trains by streaming, SOLOFusion's histories (their checkpoint form).
  std::vector<SoloFusionHistory> streams_;
  std::optional<CheckpointWriter> checkpoints_;
  std::ofstream log_;
  std::optional<GradientAllReduce> gradients_;
  StepSync sync_;
  TrainSummary summary_;
  std::chrono::steady_clock::time_point run_start_;
  std::optional<ProgressBar> bar_;
  bool done_ = false;
};

}  // namespace

TrainSummary train_model(const ExperimentConfig& cfg, const TrainOptions& opts) {
  // With a communicator this is one rank of a data-parallel group, and rank 0 alone writes the work folder.
  return TrainingRun(cfg, opts).run();
}

}  // namespace cvtocc
