#include "cvtocc/eval/evaluate.h"

#include <cmath>
#include <optional>

#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/device.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/progress.h"
#include "cvtocc/eval/occupancy_evaluator.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/infer/prediction_files.h"
#include "cvtocc/infer/stream_runner.h"

namespace cvtocc {

nlohmann::json evaluate(const ExperimentConfig& cfg, const EvalOptions& opts) {
  if (opts.weights.empty() == opts.pred_dir.empty()) {
    throw usage_error("eval: give exactly one of --ckpt (score a model) and --pred-dir (score prediction files)");
  }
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
    std::optional<StagedFolder> staged;  // all or nothing: moved into pred_out once every frame is written
    if (opts.save_predictions) staged.emplace(pred_out);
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
        opts.progress_bar);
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
