#include "cvtocc/eval/evaluate.h"

#include <cmath>
#include <map>
#include <optional>

#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/device.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/progress.h"
#include "cvtocc/distributed/process_group.h"
#include "cvtocc/eval/occupancy_evaluator.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/infer/prediction_files.h"
#include "cvtocc/infer/stream_runner.h"

namespace cvtocc {

namespace {
std::filesystem::path fs_path_with_suffix(const std::filesystem::path& p, const std::string& suffix) {
  return p.parent_path() / (p.filename().string() + suffix);
}
}  // namespace

nlohmann::json evaluate(const ExperimentConfig& cfg, const EvalOptions& opts) {
  if (opts.weights.empty() == opts.pred_dir.empty()) {
    throw usage_error("eval: give exactly one of --ckpt (score a model) and --pred-dir (score prediction files)");
  }
  Communicator solo;
  Communicator& comm = opts.comm ? *opts.comm : solo;
  if (!comm.is_root() && opts.weights.empty()) return {};  // prediction files: rank 0 scores them alone
  const auto manifest = std::make_shared<const Manifest>(load_manifest(opts.data));
  OccupancyEvaluator evaluator(*manifest, cfg.eval, cfg.data.masks);
  EvalProvenance from;
  from.config = opts.config_file;
  from.dataset = opts.data.string();
  nlohmann::json extra;
  if (!opts.weights.empty()) {
    from.method = opts.method.empty() ? "model" : opts.method;
    from.checkpoint = opts.weights.string();
    OccupancyPredictor predictor(cfg, opts.weights, opts.device);
    extra["device"] = device_name(opts.device);
    // The decision (eval.logit_adjustment) and the sweep's decisions, each scored by its own evaluator.
    for (double tau : opts.decision_sweep) {
      if (!std::isfinite(tau) || tau < 0 || tau > 10) {
        throw usage_error("eval --decision-sweep: ", tau, " is not a logit adjustment in [0, 10]");
      }
    }
    std::vector<double> weights;
    if (cfg.eval.logit_adjustment != 0 || !opts.decision_sweep.empty()) weights = resolved_class_weights(cfg, *manifest);
    const std::string where = (manifest->root / "manifest.json").string();
    const auto offsets = logit_adjustment_offsets(weights, cfg.eval.logit_adjustment, cfg.model.num_classes, where);
    predictor.set_decision_offsets(offsets);
    if (!opts.decision_sweep.empty() && weights.empty()) {
      throw usage_error("eval --decision-sweep: the config's loss weighs no class, so every τ gives the plain argmax");
    }
    std::vector<std::vector<double>> sweep_offsets;
    std::vector<OccupancyEvaluator> sweep;
    EvalConfig sweep_cfg = cfg.eval;
    sweep_cfg.ray_iou.enabled = false;  // the sweep is a diagnostic of the voxel decision
    for (double tau : opts.decision_sweep) {
      sweep_offsets.push_back(logit_adjustment_offsets(weights, tau, cfg.model.num_classes, where));
      sweep.emplace_back(*manifest, sweep_cfg, cfg.data.masks);
    }
    const auto pred_out = opts.out / "predictions";
    // All or nothing: moved into pred_out once every frame is written. Ranks other than 0 stage theirs beside
    // it (pred_out.rank<r>), and rank 0 moves their scene folders into its own before it commits.
    const auto rank_out = [&](int r) { return fs_path_with_suffix(pred_out, ".rank" + std::to_string(r)); };
    std::optional<StagedFolder> staged;
    if (opts.save_predictions && !comm.is_root()) std::filesystem::remove_all(rank_out(comm.rank()));  // a stale one
    if (opts.save_predictions) staged.emplace(comm.is_root() ? pred_out : rank_out(comm.rank()));
    int64_t unlabelled = 0;
    const auto stats = stream_split(
        cfg, manifest, cfg.eval.split, "", predictor,
        [&](const Sample& s, const PredictorOutput& out) {
          if (opts.save_predictions) {
            write_prediction(prediction_path(staged->path(), s.scenes.back(), s.frame_indices.back()), out.semantics);
          }
          if (!s.semantics.defined()) {
            ++unlabelled;
            return;
          }
          const int64_t frame = s.frame_indices.back();
          evaluator.add(s.scenes.back(), frame, s.semantics, s.valid, out.semantics, s.infov);
          for (size_t i = 0; i < sweep.size(); ++i) {
            sweep[i].add(s.scenes.back(), frame, s.semantics, s.valid, decide_classes(out.logits, sweep_offsets[i]));
          }
        },
        opts.progress_bar && comm.is_root(), SceneShard{comm.rank(), comm.size()});
    if (comm.size() > 1) {
      // One sum of every count over the ranks: the evaluators', the sweep's and the unlabelled frames.
      std::vector<int64_t> state = evaluator.counts_state();
      std::vector<size_t> sizes{state.size()};
      for (const auto& e : sweep) {
        const auto s = e.counts_state();
        sizes.push_back(s.size());
        state.insert(state.end(), s.begin(), s.end());
      }
      state.push_back(unlabelled);
      // On the group's device (NCCL takes CUDA tensors only), read back on the host.
      std::vector<torch::Tensor> t{torch::tensor(state, torch::kInt64).to(opts.device)};
      comm.all_reduce_sum(t, "the evaluation's counts");
      const auto sum = t[0].to(torch::kCPU).contiguous();
      std::vector<int64_t> all(sum.data_ptr<int64_t>(), sum.data_ptr<int64_t>() + sum.numel());
      size_t k = 0;
      for (size_t i = 0; i < sizes.size(); ++i) {
        const std::vector<int64_t> part(all.begin() + static_cast<std::ptrdiff_t>(k),
                                        all.begin() + static_cast<std::ptrdiff_t>(k + sizes[i]));
        k += sizes[i];
        (i == 0 ? evaluator : sweep[i - 1]).restore_counts_state(part);
      }
      unlabelled = all.back();
      if (staged && !comm.is_root()) staged->commit();
      comm.barrier("the prediction files of every rank");
      if (!comm.is_root()) return {};
      if (staged) {
        for (int r = 1; r < comm.size(); ++r) {
          const auto dir = rank_out(r);
          if (!std::filesystem::exists(dir)) continue;
          for (const auto& e : std::filesystem::directory_iterator(dir)) {
            std::filesystem::rename(e.path(), staged->path() / e.path().filename());
          }
          std::filesystem::remove_all(dir);
        }
      }
      extra["ranks"] = comm.size();
    }
    if (staged) staged->commit();
    extra["unlabelled_frames"] = unlabelled;
    extra["decision"] = {{"logit_adjustment", cfg.eval.logit_adjustment}, {"offsets", offsets}};
    if (!weights.empty()) extra["decision"]["class_weights"] = weights;
    if (!sweep.empty()) {
      nlohmann::json rows = nlohmann::json::array();
      for (size_t i = 0; i < sweep.size(); ++i) {
        const auto r = sweep[i].report(from);
        rows.push_back({{"logit_adjustment", opts.decision_sweep[i]},
                        {"miou", r.at("miou")},
                        {"miou_nonfree", r.at("miou_nonfree")},
                        {"occupied_iou", r.at("splits").at("binary").at("occupied_iou")},
                        {"free_iou", r.at("splits").at("binary").at("free_iou")},
                        {"confusion_matrix", r.at("confusion_matrix")}});
      }
      extra["decision_sweep"] = rows;
    }
    extra["streaming"] = {{"seconds_per_frame", {{"mean", stats.mean_seconds},
                                                 {"median", stats.median_seconds},
                                                 {"max", stats.max_seconds}}},
                          {"peak_rss_mib", stats.peak_rss_bytes / double(1 << 20)},
                          {"history_peak_mib", stats.history_peak_bytes / double(1 << 20)}};
    if (opts.save_predictions) extra["predictions"] = pred_out.string();
    // Which history the model saw (eval.history): the protocol or an ablation, and for `shuffled` from where.
    nlohmann::json history = {{"ablation", enum_name(predictor.history_ablation(), history_ablation_names())},
                              {"configured", enum_name(cfg.eval.history, history_ablation_names())}};
    if (!stats.donors.empty()) {
      std::map<std::string, int64_t> donors;
      for (const auto& d : stats.donors) ++donors[d];
      history["donor_frames"] = donors;
    }
    extra["history"] = history;
  } else {
    from.method = opts.method.empty() ? "prediction files" : opts.method;
    from.pred_dir = opts.pred_dir.string();
    if (!std::filesystem::is_directory(opts.pred_dir)) {
      throw input_error(opts.pred_dir.string(), ": no such prediction folder");
    }
    const VoxelGrid grid(manifest->grid);
    const int64_t C = static_cast<int64_t>(manifest->classes.size());
    int64_t unlabelled = 0;
    ProgressBar bar("eval", manifest->num_frames(cfg.eval.split), "frame", opts.progress_bar ? nullptr : stderr);
    for (const Scene* s : manifest->scenes_of(cfg.eval.split)) {
      for (const Frame& f : s->frames) {
        bar.advance();
        if (f.label.empty()) {
          ++unlabelled;
          continue;
        }
        const auto labels = read_occ_labels(manifest->resolve(f.label), manifest->label_format, grid.dims(), C,
                                            cfg.data.masks);
        const auto pred = read_prediction(prediction_path(opts.pred_dir, s->name, f.index), grid.dims(), C);
        evaluator.add(s->name, f.index, labels.semantics, labels.valid, pred, labels.infov);
      }
    }
    bar.finish();
    extra["unlabelled_frames"] = unlabelled;
  }
  if (evaluator.frames() == 0) {
    throw input_error(opts.data.string(), ": split '", cfg.eval.split, "' has no labelled frames to evaluate");
  }
  const auto report = evaluator.report(from, extra);
  write_report(opts.out, report);
  return report;
}

}  // namespace cvtocc
