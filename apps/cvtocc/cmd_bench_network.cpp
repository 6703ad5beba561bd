// cvtocc bench model | cost-volume: time and peak memory of the network and of the cost-volume construction.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <optional>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "cli_common.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/device.h"
#include "cvtocc/core/large_tensor.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/geometry/line_of_sight.h"
#include "cvtocc/models/fusion/cost_volume.h"
#include "cvtocc/models/occupancy_model.h"
#include "cvtocc/ops/cost_volume_conv.h"
#include "cvtocc/ops/cost_volume_sampling.h"
#include "cvtocc/synth/camera_rig.h"

namespace cvtocc::cli {

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
double mib(int64_t bytes) { return static_cast<double>(bytes) / (1024.0 * 1024.0); }

/// The synthetic rig matching the camera count (Waymo-like 5 or nuScenes-like 6) for a front image of H x W.
torch::Tensor rig_ego2img(int64_t N, int64_t H, int64_t W) {
  if (N != 5 && N != 6) throw usage_error("bench model: model.num_cameras must be 5 or 6 (the synthetic rigs), got ", N);
  return stack_ego2img(synth::make_rig(N == 5 ? synth::RigKind::Waymo5 : synth::RigKind::Nuscenes6, W, H));
}

/// Poses of T frames driving along x at `speed` m per frame with a slight yaw drift; current last.
torch::Tensor driving_poses(int64_t T, double speed) {
  auto poses = torch::eye(4, torch::kFloat64).repeat({T, 1, 1});
  for (int64_t k = 0; k < T; ++k) {
    const double back = static_cast<double>(T - 1 - k);
    const double yaw = -0.01 * back;
    poses[k][0][0] = std::cos(yaw);
    poses[k][0][1] = -std::sin(yaw);
    poses[k][1][0] = std::sin(yaw);
    poses[k][1][1] = std::cos(yaw);
    poses[k][0][3] = -speed * back;
  }
  return poses;
}

struct Measured {
  double first_seconds = 0;  ///< the first run (cold: fresh memory from the system)
  double seconds = 1e300;    ///< the fastest run
  int64_t peak_bytes = 0;    ///< peak RSS above the RSS before the inputs were made, the largest over runs
  int runs = 0;

  void add(double s, int64_t peak) {
    if (runs++ == 0) first_seconds = s;
    seconds = std::min(seconds, s);
    peak_bytes = std::max(peak_bytes, peak);
  }
};

}  // namespace

void add_bench_network_commands(CLI::App* bench, const GlobalOptions& globals) {
  // ---- bench cost-volume --------------------------------------------------------------------------------
  struct CvOptions {
    std::string preset = "paper";
    int repeat = 0;
    std::vector<std::string> parts = {"op", "reference", "module", "fused"};
    double block_mib = 0;
    std::string json;
  };
  auto cv = std::make_shared<CvOptions>();
  auto* c = bench->add_subcommand("cost-volume", "time and peak memory of the cost-volume op, its grid_sample reference and the whole module, the volume written out or fused with conv_head");
  c->add_option("--preset", cv->preset, "paper (200x200x16, 7 frames x 9 scales, 16 channels) | tiny (50x50x8, 4 x 9, 8)")
      ->check(CLI::IsMember({"paper", "tiny"}));
  c->add_option("--repeat", cv->repeat, "runs of each part; the first and the fastest are reported; default: paper 2, tiny 3")
      ->check(in_range(1, 1000));
  c->add_option("--parts", cv->parts,
                "which parts to run: op, reference, head (the op, then conv_head's convolution on the volume), "
                "fused-head (the two fused: ops::cost_volume_conv), module (the volume written out), fused (the module "
                "with the volume fused with conv_head), op-backward (the op's gradient pass, after a forward), module-train and "
                "fused-train (the module's forward and backward with the current BEV and the parameters needing "
                "gradients, the history not: a training step's fusion); default: op, reference, module, fused")
      ->check(CLI::IsMember({"op", "reference", "head", "fused-head", "module", "fused", "op-backward", "module-train",
                             "fused-train"}))
      ->delimiter(',');
  c->add_option("--block-mib", cv->block_mib,
                "fused-head: the cost volume's block size in MiB (ops::CostVolumeConvOptions::block_bytes); default: the op's")
      ->check(in_range(1, 65536));
  c->add_option("--json", cv->json, "also write the figures as JSON to this file; default: none");
  c->callback([cv, &globals]() {
    torch::manual_seed(globals.seed);
    torch::NoGradGuard no_grad;
    const bool paper = cv->preset == "paper";
    GridConfig g;
    if (!paper) g.voxel_size = {1.6, 1.6, 0.8};
    const VoxelGrid grid(g);
    const int64_t T = paper ? 7 : 4, C = paper ? 16 : 8, Z = grid.size_z(), H = grid.size_y(), W = grid.size_x();
    const int repeat = cv->repeat > 0 ? cv->repeat : (paper ? 2 : 3);
    const auto scales = round_scales_to_float32(default_line_of_sight_scales());
    const int64_t S = static_cast<int64_t>(scales.size());
    const int64_t out_bytes = T * S * C * Z * H * W * 4, in_bytes = T * C * Z * H * W * 4;
    const auto dev = globals.compute_device;  // peaks are the host's resident memory (device memory is not read)
    auto measure = [&](const std::function<torch::Tensor(const torch::Tensor&, const torch::Tensor&)>& f) {
      Measured m;
      for (int r = 0; r < repeat; ++r) {
        const int64_t base = current_rss_bytes();
        reset_peak_rss();
        const auto volumes = torch::randn({T, C, Z, H, W}).to(dev);
        const auto rel = relative_transforms(driving_poses(T, 1.0));
        synchronize(dev);
        const auto t0 = Clock::now();
        const auto out = f(volumes, rel);
        synchronize(dev);
        m.add(seconds_since(t0), peak_rss_bytes() - base);
      }
      return m;
    };
    const auto has = [&](const char* part) {
      return std::find(cv->parts.begin(), cv->parts.end(), part) != cv->parts.end();
    };
    std::optional<Measured> op, ref, mod, back;
    if (has("op")) op = measure([&](const torch::Tensor& v, const torch::Tensor& r) {
      return ops::cost_volume_sample(v, r, scales, grid, T); });
    if (has("reference")) ref = measure([&](const torch::Tensor& v, const torch::Tensor& r) {
      return ops::cost_volume_sample_reference(v, r, scales, grid, T); });
    // conv_head's convolution alone (1008 -> 16, 3x3x3 at paper scale) on the written-out volume and fused with
    // the sampling: what the fused op saves, without the rest of TemporalNet.
    const int64_t head_out = 16;
    const auto head_weight = (torch::randn({head_out, T * S * C, 3, 3, 3}) * 0.01).to(dev);
    std::optional<Measured> head, fused_head;
    std::optional<double> head_diff;
    if (has("head")) head = measure([&](const torch::Tensor& v, const torch::Tensor& r) {
      return ops::cost_volume_conv_reference(v.unbind(0), r, scales, grid, T, {}, ops::SampleMask::StrictRange,
                                             head_weight, {}); });
    ops::CostVolumeConvOptions head_options;
    if (cv->block_mib > 0) head_options.block_bytes = static_cast<int64_t>(cv->block_mib * 1024 * 1024);
    if (has("fused-head")) fused_head = measure([&](const torch::Tensor& v, const torch::Tensor& r) {
      return ops::cost_volume_conv(v.unbind(0), r, scales, grid, T, {}, ops::SampleMask::StrictRange, head_weight, {},
                                   head_options); });
    if (head && fused_head) {
      const auto volumes = torch::randn({T, C, Z, H, W}).to(dev);
      const auto rel = relative_transforms(driving_poses(T, 1.0));
      const auto a = ops::cost_volume_conv_reference(volumes.unbind(0), rel, scales, grid, T, {},
                                                     ops::SampleMask::StrictRange, head_weight, {});
      const auto b = ops::cost_volume_conv(volumes.unbind(0), rel, scales, grid, T, {}, ops::SampleMask::StrictRange,
                                           head_weight, {}, head_options);
      head_diff = ((a - b).abs().max() / a.abs().max()).item<double>();
    }
    if (has("op-backward")) {
      // The gradient pass alone: a dense random output gradient back to the volumes, after an untimed forward.
      torch::AutoGradMode grad_mode(true);
      back = Measured{};
      for (int r = 0; r < repeat; ++r) {
        const auto volumes = torch::randn({T, C, Z, H, W}).to(dev).requires_grad_();
        const auto rel = relative_transforms(driving_poses(T, 1.0));
        const auto out = ops::cost_volume_sample(volumes, rel, scales, grid, T);
        const auto grad = torch::randn_like(out);  // as dense as the gradient TemporalNet hands back
        const int64_t base = current_rss_bytes();
        reset_peak_rss();
        synchronize(dev);
        const auto t0 = Clock::now();
        out.backward(grad);
        synchronize(dev);
        back->add(seconds_since(t0), peak_rss_bytes() - base);
      }
    }
    // Agreement on one shared input (after the timed runs, so their peaks stay separate).
    std::optional<double> max_diff;
    if (op && ref) {
      const auto volumes = torch::randn({T, C, Z, H, W}).to(dev);
      const auto rel = relative_transforms(driving_poses(T, 1.0));
      max_diff = (ops::cost_volume_sample(volumes, rel, scales, grid, T) -
                  ops::cost_volume_sample_reference(volumes, rel, scales, grid, T)).abs().max().item<double>();
    }
    // The module (sampling, TemporalNet, gate) in inference, the volume written out or fused with conv_head,
    // and a training step's fusion (forward + backward); one module, so both heads have the same weights.
    CostVolumeOptions mopt;
    mopt.grid = g;
    mopt.channels = C;
    mopt.slots = T;
    CostVolumeFusion module(mopt);
    module->to(dev);
    std::optional<Measured> fused, mod_train, fused_train;
    std::optional<double> fused_diff;
    const auto run_module = [&](CostVolumeHead mode) {
      module->eval();
      module->set_head_mode(mode);
      Measured m;
      for (int r = 0; r < repeat; ++r) {
        const int64_t base = current_rss_bytes();
        reset_peak_rss();
        const auto bev = torch::randn({T, H * W, C * Z}).to(dev);
        const auto poses = driving_poses(T, 1.0);
        synchronize(dev);
        const auto t0 = Clock::now();
        const auto out = module->forward(bev, poses);
        synchronize(dev);
        m.add(seconds_since(t0), peak_rss_bytes() - base);
      }
      return m;
    };
    const auto run_training = [&](CostVolumeHead mode) {
      module->train();
      module->set_head_mode(mode);
      torch::AutoGradMode grad_mode(true);
      Measured m;
      for (int r = 0; r < repeat; ++r) {
        module->zero_grad();
        const int64_t base = current_rss_bytes();
        reset_peak_rss();
        const auto history = torch::randn({T - 1, H * W, C * Z}).to(dev);
        const auto current = torch::randn({H * W, C * Z}).to(dev).requires_grad_();
        const auto poses = driving_poses(T, 1.0);
        synchronize(dev);
        const auto t0 = Clock::now();
        const auto out = module->forward(history, current, poses, {});
        (out.bev.sum() + out.refine_logits.sum()).backward();
        synchronize(dev);
        m.add(seconds_since(t0), peak_rss_bytes() - base);
      }
      return m;
    };
    if (has("module")) mod = run_module(CostVolumeHead::Materialised);
    if (has("fused")) fused = run_module(CostVolumeHead::Fused);
    if (has("module") && has("fused")) {
      // Agreement of the two heads' refine logits on one input (relative to their largest value).
      module->eval();
      const auto bev = torch::randn({T, H * W, C * Z}).to(dev);
      const auto poses = driving_poses(T, 1.0);
      module->set_head_mode(CostVolumeHead::Materialised);
      const auto a = module->forward(bev, poses).refine_logits;
      module->set_head_mode(CostVolumeHead::Fused);
      const auto b = module->forward(bev, poses).refine_logits;
      fused_diff = ((a - b).abs().max() / a.abs().max()).item<double>();
    }
    if (has("module-train")) mod_train = run_training(CostVolumeHead::Materialised);
    if (has("fused-train")) fused_train = run_training(CostVolumeHead::Fused);
    const BuildInfo info = build_info();
    std::printf("bench cost-volume --preset %s: grid %lldx%lldx%lld, %lld frames x %lld scales x %lld channels; %d threads, on %s\n",
                cv->preset.c_str(), (long long)W, (long long)H, (long long)Z, (long long)T, (long long)S, (long long)C,
                info.threads, device_name(dev).c_str());
    std::printf("  inputs %.1f MiB, output %.1f MiB (bound for the op: (inputs + output) x 1.1 = %.1f MiB)\n",
                mib(in_bytes), mib(out_bytes), mib(in_bytes + out_bytes) * 1.1);
    std::printf("  %-34s %11s %11s %14s   (%d runs)\n", "", "first run", "fastest", "peak", repeat);
    const auto row = [](const char* name, const std::optional<Measured>& m) {
      if (m) std::printf("  %-34s %9.3f s %9.3f s %10.1f MiB\n", name, m->first_seconds, m->seconds, mib(m->peak_bytes));
    };
    row("op (cost_volume_sample)", op);
    row("reference (grid_sample per scale)", ref);
    row("head (op + conv_head's conv)", head);
    if (fused_head) std::printf("  (fused head: blocks of at most %.0f MiB)\n", mib(head_options.block_bytes));
    row("head, fused (cost_volume_conv)", fused_head);
    row("module (op + TemporalNet + gate)", mod);
    row("module, fused with conv_head", fused);
    row("op backward (after a forward)", back);
    row("module training (fwd + bwd)", mod_train);
    row("module training, fused (fwd + bwd)", fused_train);
    if (op && ref)
      std::printf("  op / reference time: first run %.3f, fastest %.3f\n", op->first_seconds / ref->first_seconds,
                  op->seconds / ref->seconds);
    if (max_diff) std::printf("  op max |diff| vs reference: %.3g\n", *max_diff);
    const auto ratio = [](const char* what, const std::optional<Measured>& a, const std::optional<Measured>& b) {
      if (a && b)
        std::printf("  %s fused / written out: time (fastest) %.3f, peak %.3f\n", what, a->seconds / b->seconds,
                    static_cast<double>(a->peak_bytes) / static_cast<double>(std::max<int64_t>(1, b->peak_bytes)));
    };
    ratio("head", fused_head, head);
    if (head_diff) std::printf("  fused vs written-out head: max |diff| / max |output| = %.3g\n", *head_diff);
    ratio("module", fused, mod);
    ratio("training", fused_train, mod_train);
    if (fused_diff) std::printf("  fused vs written-out refine logits: max |diff| / max |logit| = %.3g\n", *fused_diff);
    if (!cv->json.empty()) {
      nlohmann::json j = {{"bench", "cost-volume"}, {"preset", cv->preset}, {"threads", info.threads},
                          {"device", device_name(dev)},
                          {"input_bytes", in_bytes}, {"output_bytes", out_bytes},
                          {"cvtocc", info.version + " " + info.commit}};
      const auto put = [&](const char* name, const std::optional<Measured>& m) {
        if (m) j[name] = {{"first_seconds", m->first_seconds}, {"seconds", m->seconds}, {"peak_bytes", m->peak_bytes}, {"runs", m->runs}};
      };
      put("op", op);
      put("reference", ref);
      put("module", mod);
      put("op_backward", back);
      put("head", head);
      put("fused_head", fused_head);
      if (head_diff) j["fused_head_relative_diff"] = *head_diff;
      if (fused_head) j["fused_head_block_bytes"] = head_options.block_bytes;
      put("fused", fused);
      put("module_train", mod_train);
      put("fused_train", fused_train);
      if (max_diff) j["max_abs_diff"] = *max_diff;
      if (fused_diff) j["fused_relative_diff"] = *fused_diff;
      write_text_atomically(cv->json, j.dump(1) + "\n");
    }
  });

  // ---- bench model ----------------------------------------------------------------------------------------
  struct ModelOptions {
    ConfigOptions config;
    int iters = 1;
    bool history = true;
    int profile = 0;
    bool profile_shapes = false;
    bool plain_paths = false;
    std::string json;
  };
  auto mo = std::make_shared<ModelOptions>();
  auto* m = bench->add_subcommand("model", "time and peak memory of one forward pass per stage at the config's input size");
  mo->config.add_to(m, true);
  m->add_option("--iters", mo->iters, "timed forward passes after one warm-up; default: 1")->check(positive());
  m->add_flag("!--no-history", mo->history,
              "a stream's first frame (an empty history: each method's first-frame rule); default: a full history");
  m->add_option("--profile", mo->profile,
                "then profile one more (untimed) pass per op and print the N largest ops by self time; default: 0 (off)")
      ->check(non_negative());
  m->add_flag("--profile-shapes", mo->profile_shapes, "--profile: tell ops apart by their input shapes too");
  m->add_flag("--plain-paths", mo->plain_paths,
              "run with the fast paths off (BatchNorm not folded, ...: the network's set_fast_paths); default: on");
  m->add_option("--json", mo->json, "also write the figures as JSON to this file; default: none");
  m->callback([mo, &globals]() {
    const ExperimentConfig cfg = mo->config.resolve();
    torch::manual_seed(globals.seed);
    torch::NoGradGuard no_grad;
    const int64_t base = current_rss_bytes();
    reset_peak_rss();
    const auto dev = globals.compute_device;
    const OccupancyModel net = make_occupancy_model(cfg.model, cfg.grid);
    net->eval();
    net->set_fast_paths(!mo->plain_paths);
    net->to(dev);
    const int64_t H = cfg.model.input_size[0], W = cfg.model.input_size[1], N = cfg.model.num_cameras;
    StreamFrame frame;
    frame.images = (torch::rand({N, 3, H, W}) * 255).to(dev);
    frame.ego2img = rig_ego2img(N, H, W);
    frame.image_h = H;
    frame.image_w = W;
    // A full stream state of random contents (the frames the history holds), or an empty one (--no-history: a
    // stream's first frame, each method's first-frame rule), of the unnamed stream that random_stream makes.
    StreamOptions stream_opts;
    stream_opts.offsets = cfg.data.temporal.test_offsets;
    stream_opts.zero_bev_when_empty = cfg.data.temporal.zero_bev_when_empty;
    const int64_t hist = mo->history ? net->stream_length(stream_opts) : 0;
    const auto poses = driving_poses(hist + 1, 1.0);
    frame.ego2global = poses[hist];
    const auto state = net->random_stream(stream_opts, poses.slice(0, 0, hist), frame.ego2img, H, W);
    int64_t fused = 0;  // the BEVs the fusion saw
    const auto pass = [&] {
      // Each pass from the same state: the step advances a copy (the tensors shared, the frame's own entry dropped).
      const auto copy = state->clone();
      auto out = net->stream_step(frame, *copy);
      fused = out.history_frames;
      return out;
    };
    const int64_t model_bytes = peak_rss_bytes() - base;
    // The stages in the network's order (the BEVFormer family's four, SOLOFusion's own), then the total.
    std::vector<std::string> stages;
    std::map<std::string, double> best;
    int64_t peak = 0;
    // The network's own forward pass, timed per stage inside it (the path training and streaming run: the
    // aligned TSA input, the camera-centre line of sight and the copies control included).
    net->set_stage_timing(true);
    for (int it = 0; it <= mo->iters; ++it) {  // iteration 0 warms up
      synchronize(dev);
      const auto t0 = Clock::now();
      const auto out = pass();
      synchronize(dev);
      const double total = seconds_since(t0);
      if (it > 0) {
        for (const auto& [name, sec] : out.stage_seconds) {
          if (!best.count(name)) {
            stages.push_back(name);
            best[name] = sec;
          }
          best[name] = std::min(best[name], sec);
        }
        best["total"] = best.count("total") ? std::min(best["total"], total) : total;
      }
      peak = std::max(peak, peak_rss_bytes() - base);
    }
    stages.push_back("total");
    // The profile comes from one more pass, untimed: recording every op slows the memory-bound ones.
    std::vector<OpTime> ops;
    if (mo->profile > 0) {
      OpProfiler profiler;
      profiler.start(mo->profile_shapes);
      (void)pass();
      ops = profiler.stop();
    }
    const BuildInfo info = build_info();
    std::printf("bench model --config %s: %lld cameras x %lldx%lld, grid %lldx%lldx%lld, %s, %lld history frames "
                "(%lld fused); %d threads\n",
                mo->config.file.c_str(), (long long)N, (long long)H, (long long)W, (long long)net->grid().size_x(),
                (long long)net->grid().size_y(), (long long)net->grid().size_z(), cfg.model.method().c_str(),
                (long long)hist, (long long)fused, info.threads);
    if (!dev.is_cpu()) std::printf("  on %s (the peaks below are the host's memory)\n", device_name(dev).c_str());
    nlohmann::json j = {{"bench", "model"}, {"config", mo->config.file}, {"threads", info.threads},
                        {"device", device_name(dev)},
                        {"fast_paths", !mo->plain_paths},
                        {"input_size", cfg.model.input_size}, {"history_frames", hist}, {"fused_frames", fused},
                        {"cvtocc", info.version + " " + info.commit}};
    for (const auto& name : stages) {
      std::printf("  %-16s %9.3f s\n", name.c_str(), best[name]);
      j["seconds"][name] = best[name];
    }
    std::printf("  peak memory: %.1f MiB above start (model and inputs %.1f MiB)\n", mib(peak), mib(model_bytes));
    j["peak_bytes"] = peak;
    j["model_and_inputs_bytes"] = model_bytes;
    if (large_block_allocator_installed()) {
      // The cached blocks are resident, so they count in the peak (--cpu-block-cache sets their bound).
      const auto a = large_block_allocator_stats();
      std::printf("  CPU block allocator (--cpu-block-cache): %lld blocks mapped, %lld requests served from the cache, "
                  "%.1f MiB cached at the end\n", (long long)a.maps, (long long)a.reuses, mib(a.cached_bytes));
      j["block_allocator"] = {{"maps", a.maps}, {"reuses", a.reuses}, {"cached_bytes", a.cached_bytes}};
    }
    if (!ops.empty()) print_op_profile(ops, 1, mo->profile, "pass", j);
    const LayerMacsList ranges = net->layer_macs(H, W);  // the network's own ranges and counts, in forward order
    if (!ops.empty() && !ranges.empty()) {
      // The named layer ranges of the same pass, with their arithmetic rate (total time: nested ops included).
      std::map<std::string, int64_t> macs;
      for (const auto& r : ranges) macs[r.scope] = r.macs;
      std::printf("  per layer (the profiled pass's named ranges; the profiler slows memory-bound ops):\n");
      std::printf("  %-32s %6s %10s %12s %9s\n", "layer", "calls", "total s", "MMAC", "GFLOP/s");
      // In the forward's order, then any other range.
      std::vector<const OpTime*> layers;
      for (const auto& op : ops)
        if (op.name.rfind(layer_scope(""), 0) == 0) layers.push_back(&op);
      const auto rank = [&](const OpTime* op) {
        size_t i = 0;
        while (i < ranges.size() && ranges[i].scope != op->name) ++i;
        return i;
      };
      std::stable_sort(layers.begin(), layers.end(), [&](const OpTime* a, const OpTime* b) { return rank(a) < rank(b); });
      for (const OpTime* p : layers) {
        const OpTime& op = *p;
        const auto it = macs.find(op.name);
        const double gmac = it == macs.end() ? 0.0 : static_cast<double>(it->second) / 1e9;
        std::printf("  %-32s %6lld %10.3f %12.1f %9.1f\n", op.name.substr(6).c_str(), (long long)op.calls,
                    op.total_seconds, gmac * 1e3, gmac > 0 ? 2 * gmac / op.total_seconds : 0.0);
        j["layers"][op.name.substr(6)] = {{"calls", op.calls}, {"total_seconds", op.total_seconds},
                                          {"macs", it == macs.end() ? 0 : it->second}};
      }
    }
    if (!mo->json.empty()) write_text_atomically(mo->json, j.dump(1) + "\n");
  });
}

}  // namespace cvtocc::cli
