#include "cvtocc/eval/occupancy_evaluator.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/data/dataset_stats.h"
#include "cvtocc/eval/occupancy_metrics.h"
#include "cvtocc/geometry/voxel_grid.h"

namespace cvtocc {

double fast_speed_threshold(const Manifest& manifest, const EvalConfig& cfg) {
  if (cfg.speed_split == SpeedSplit::Threshold) return cfg.fast_speed_threshold;
  std::vector<double> v;
  for (const Scene* s : manifest.scenes_of(cfg.split)) v.push_back(scene_speed(*s));
  if (v.empty()) return cfg.fast_speed_threshold;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::vector<SceneSpeed> scene_speeds(const Manifest& manifest, const std::string& split, double threshold) {
  std::vector<SceneSpeed> out;
  for (const Scene* s : manifest.scenes_of(split)) {
    SceneSpeed sp{s->name, scene_speed(*s), false};
    sp.fast = sp.metres_per_frame > threshold;
    out.push_back(sp);
  }
  return out;
}

OccupancyEvaluator::OccupancyEvaluator(const Manifest& manifest, const EvalConfig& cfg, const MaskPolicy& masks)
    : manifest_(manifest),
      cfg_(cfg),
      masks_(masks),
      overall_(static_cast<int64_t>(manifest.classes.size())),
      near_m_(overall_.num_classes()),
      far_m_(overall_.num_classes()),
      fast_m_(overall_.num_classes()),
      slow_m_(overall_.num_classes()) {
  speed_threshold_ = fast_speed_threshold(manifest, cfg);
  for (const auto& s : scene_speeds(manifest, cfg.split, speed_threshold_)) speeds_[s.scene] = s;
  const VoxelGrid grid(manifest.grid);
  const auto& r = manifest.grid.point_cloud_range;
  range_reach_ = std::max(std::abs(r[0]), std::abs(r[3]));
  range_boundary_ = cfg.range_split * range_reach_;
  const auto x = grid.axis_centres(0);
  near_ = (x.abs() < range_boundary_).view({-1, 1, 1});
  if (cfg.ray_iou.enabled) rays_.emplace(manifest, cfg.ray_iou);
}

std::vector<int64_t> OccupancyEvaluator::counts_state() const {
  std::vector<int64_t> out;
  for (const ConfusionMatrix* m : {&overall_, &near_m_, &far_m_, &fast_m_, &slow_m_}) {
    const auto c = m->counts().to(torch::kInt64).contiguous();
    out.insert(out.end(), c.data_ptr<int64_t>(), c.data_ptr<int64_t>() + c.numel());
  }
  if (rays_) {
    const RayCounts& r = rays_->counts();
    out.insert(out.end(), r.gt.begin(), r.gt.end());
    out.insert(out.end(), r.pred.begin(), r.pred.end());
    for (const auto& row : r.tp) out.insert(out.end(), row.begin(), row.end());
    out.push_back(r.rays);
    out.push_back(r.origins);
    out.push_back(rays_->frames());
  }
  out.push_back(frames_);
  return out;
}

void OccupancyEvaluator::restore_counts_state(const std::vector<int64_t>& state) {
  CVTOCC_INTERNAL_CHECK(state.size() == counts_state().size(), "restore_counts_state: ", state.size(),
                        " counts for ", counts_state().size());
  size_t k = 0;
  const auto take = [&](size_t n) {
    std::vector<int64_t> v(state.begin() + static_cast<std::ptrdiff_t>(k),
                           state.begin() + static_cast<std::ptrdiff_t>(k + n));
    k += n;
    return v;
  };
  for (ConfusionMatrix* m : {&overall_, &near_m_, &far_m_, &fast_m_, &slow_m_}) {
    const int64_t C = m->num_classes();
    auto v = take(static_cast<size_t>(C * C));
    *m = ConfusionMatrix::from_counts(torch::tensor(v, torch::kInt64).view({C, C}));
  }
  if (rays_) {
    RayCounts r = rays_->counts();
    r.gt = take(r.gt.size());
    r.pred = take(r.pred.size());
    for (auto& row : r.tp) row = take(row.size());
    r.rays = take(1)[0];
    r.origins = take(1)[0];
    const int64_t ray_frames = take(1)[0];
    rays_->restore(std::move(r), ray_frames);
  }
  frames_ = take(1)[0];
}

void OccupancyEvaluator::add(const std::string& scene, int64_t frame_index, const torch::Tensor& gt,
                             const torch::Tensor& valid, const torch::Tensor& pred, const torch::Tensor& fov) {
  if (rays_) rays_->add(scene, frame_index, gt, pred, fov);
  const auto v = valid.to(torch::kBool);
  overall_.add(gt, pred, v);
  near_m_.add(gt, pred, v & near_);
  far_m_.add(gt, pred, v & ~near_);
  const auto it = speeds_.find(scene);
  if (it != speeds_.end()) (it->second.fast ? fast_m_ : slow_m_).add(gt, pred, v);
  ++frames_;
}

namespace {
nlohmann::json number(double v) { return std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v); }

nlohmann::json matrix_json(const ConfusionMatrix& m) {
  nlohmann::json rows = nlohmann::json::array();
  const auto acc = m.counts().accessor<int64_t, 2>();
  for (int64_t i = 0; i < m.num_classes(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (int64_t j = 0; j < m.num_classes(); ++j) row.push_back(acc[i][j]);
    rows.push_back(row);
  }
  return rows;
}
}  // namespace

nlohmann::json OccupancyEvaluator::report(const EvalProvenance& from, const nlohmann::json& extra) const {
  const auto fmt = manifest_.label_format;
  const int64_t free = manifest_.free_label;
  const auto all = score(overall_, fmt, free);
  nlohmann::json j;
  const BuildInfo info = build_info();
  j["cvtocc_version"] = info.version;
  j["cvtocc_commit"] = info.commit;
  j["method"] = from.method;
  j["config"] = from.config;
  j["checkpoint"] = from.checkpoint;
  j["pred_dir"] = from.pred_dir;
  j["dataset"] = {{"path", from.dataset}, {"name", manifest_.dataset}, {"split", cfg_.split},
                  {"label_format", label_format_name(fmt)}};
  j["mask_policy"] = masks_.describe(fmt);
  j["classes"] = manifest_.classes;
  j["free_label"] = free;
  std::vector<std::string> headline;
  for (int64_t c : headline_classes(fmt, overall_.num_classes(), free)) headline.push_back(manifest_.classes[c]);
  j["headline_classes"] = headline;
  j["headline_definition"] = fmt == LabelFormat::Occ3dWaymo
                                 ? "mean IoU of the 14 classes without FREE and MOTORCYCLE (the paper's Waymo mIoU)"
                                 : "mean IoU of the 17 non-free classes (the paper's nuScenes mIoU)";
  j["frames"] = frames_;
  j["voxels"] = all.voxels;
  j["miou"] = number(all.miou);
  j["miou_nonfree"] = number(all.miou_nonfree);
  nlohmann::json per_class = nlohmann::json::object();
  for (size_t c = 0; c < all.iou.size(); ++c) per_class[manifest_.classes[c]] = number(all.iou[c]);
  j["per_class_iou"] = per_class;
  j["confusion_matrix"] = matrix_json(overall_);
  const auto near = score(near_m_, fmt, free), far = score(far_m_, fmt, free);
  const auto fast = score(fast_m_, fmt, free), slow = score(slow_m_, fmt, free);
  nlohmann::json fast_scenes = nlohmann::json::array(), slow_scenes = nlohmann::json::array();
  for (const auto& [name, s] : speeds_) {
    (s.fast ? fast_scenes : slow_scenes).push_back({{"scene", name}, {"metres_per_frame", s.metres_per_frame}});
  }
  j["splits"] = {
      {"binary", {{"occupied_iou", number(all.occupied_iou)}, {"free_iou", number(all.free_iou)}}},
      {"range",
       {{"axis", "|x|"},
        {"near", {{"metres", {0.0, range_boundary_}}, {"miou", number(near.miou)}, {"voxels", near.voxels}}},
        {"far", {{"metres", {range_boundary_, range_reach_}}, {"miou", number(far.miou)}, {"voxels", far.voxels}}}}},
      {"speed",
       {{"threshold_metres_per_frame", speed_threshold_},
        {"rule", enum_name(cfg_.speed_split, speed_split_names())},
        {"fast", {{"miou", number(fast.miou)}, {"voxels", fast.voxels}, {"scenes", fast_scenes}}},
        {"slow", {{"miou", number(slow.miou)}, {"voxels", slow.voxels}, {"scenes", slow_scenes}}}}}};
  if (rays_) j["ray_iou"] = rays_->json(headline_classes(fmt, overall_.num_classes(), free));
  for (const auto& [k, v] : extra.items()) j[k] = v;
  return j;
}

namespace {
std::string pct(const nlohmann::json& v) {
  if (v.is_null()) return "–";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", 100.0 * v.get<double>());
  return buf;
}
}  // namespace

std::string report_markdown(const nlohmann::json& r) {
  std::ostringstream md;
  md << "# Occupancy evaluation\n\n";
  md << "- method: " << r.value("method", "") << "\n";
  if (!r.value("config", std::string()).empty()) md << "- config: `" << r["config"].get<std::string>() << "`\n";
  if (!r.value("checkpoint", std::string()).empty()) md << "- checkpoint: `" << r["checkpoint"].get<std::string>() << "`\n";
  if (!r.value("pred_dir", std::string()).empty()) md << "- predictions: `" << r["pred_dir"].get<std::string>() << "`\n";
  md << "- dataset: `" << r["dataset"]["path"].get<std::string>() << "` (" << r["dataset"]["name"].get<std::string>()
     << ", split " << r["dataset"]["split"].get<std::string>() << ", " << r["frames"].get<int64_t>() << " frames)\n";
  md << "- mask policy: " << r["mask_policy"].get<std::string>() << "\n";
  if (r.contains("decision") && r["decision"].value("logit_adjustment", 0.0) != 0.0) {
    md << "- decision: argmax of logit - " << r["decision"]["logit_adjustment"].get<double>()
       << " * log(class weight) (eval.logit_adjustment)\n";
  }
  md << "- mIoU: " << r["headline_definition"].get<std::string>() << "\n";
  const bool rays = r.contains("ray_iou") && r["ray_iou"].is_object();
  if (rays) {
    const auto& p = r["ray_iou"]["protocol"];
    char buf[256];
    std::snprintf(buf, sizeof(buf),
                  "- RayIoU: SparseOcc's protocol, sensor %s, %d rays per origin, %.1f origins per frame, %lld rays "
                  "kept%s (docs/metrics.md)\n",
                  p["sensor"].get<std::string>().c_str(), p["rays_per_origin"].get<int>(),
                  r["ray_iou"]["origins_per_frame"].get<double>(),
                  static_cast<long long>(r["ray_iou"]["rays"].get<int64_t>()),
                  p["field_of_view_only"].get<bool>() ? " (ground-truth hits in the cameras' field of view)" : "");
    md << buf;
  }
  md << "- cvtocc " << r["cvtocc_version"].get<std::string>() << " (" << r["cvtocc_commit"].get<std::string>() << ")\n\n";
  md << "IoU in %.\n\n| mIoU |" << (rays ? " RayIoU |" : "");
  for (const auto& c : r["headline_classes"]) md << " " << c.get<std::string>() << " |";
  md << "\n|---|" << (rays ? "---|" : "");
  for (size_t i = 0; i < r["headline_classes"].size(); ++i) md << "---|";
  md << "\n| " << pct(r["miou"]) << " |";
  if (rays) md << " " << pct(r["ray_iou"]["rayiou"]) << " |";
  for (const auto& c : r["headline_classes"]) md << " " << pct(r["per_class_iou"][c.get<std::string>()]) << " |";
  const auto& s = r["splits"];
  const auto near = s["range"]["near"]["metres"], far = s["range"]["far"]["metres"];
  char nb[64], fb[64];
  std::snprintf(nb, sizeof(nb), "[%g, %g] m", near[0].get<double>(), near[1].get<double>());
  std::snprintf(fb, sizeof(fb), "[%g, %g] m", far[0].get<double>(), far[1].get<double>());
  md << "\n\n| mIoU | Non-Free | Free | " << nb << " | " << fb << " | Fast | Slow | non-free mIoU |";
  std::vector<std::string> thresholds;
  if (rays) {
    for (const auto& t : r["ray_iou"]["protocol"]["thresholds_m"]) thresholds.push_back(ray_iou_key(t.get<double>()));
    md << " RayIoU |";
    for (const auto& k : thresholds) md << " RayIoU" << k.substr(6) << " |";
  }
  md << "\n|---|---|---|---|---|---|---|---|";
  for (size_t i = 0; rays && i < thresholds.size() + 1; ++i) md << "---|";
  md << "\n| " << pct(r["miou"]) << " | " << pct(s["binary"]["occupied_iou"]) << " | " << pct(s["binary"]["free_iou"])
     << " | " << pct(s["range"]["near"]["miou"]) << " | " << pct(s["range"]["far"]["miou"]) << " | "
     << pct(s["speed"]["fast"]["miou"]) << " | " << pct(s["speed"]["slow"]["miou"]) << " | " << pct(r["miou_nonfree"])
     << " |";
  if (rays) {
    md << " " << pct(r["ray_iou"]["rayiou"]) << " |";
    for (const auto& k : thresholds) md << " " << pct(r["ray_iou"]["at_threshold"][k]) << " |";
  }
  md << "\n\n";
  md << "Fast: scenes above " << s["speed"]["threshold_metres_per_frame"].get<double>() << " m per frame ("
     << s["speed"]["fast"]["scenes"].size() << " fast, " << s["speed"]["slow"]["scenes"].size()
     << " slow). Binary: classes merged into occupied / free. Range: |x| of the voxel centre.\n\n";
  md << "| class | IoU |";
  for (const auto& k : thresholds) md << " RayIoU" << k.substr(6) << " |";
  md << "\n|---|---|";
  for (size_t i = 0; i < thresholds.size(); ++i) md << "---|";
  md << "\n";
  for (const auto& c : r["classes"]) {
    const std::string name = c.get<std::string>();
    md << "| " << name << " | " << pct(r["per_class_iou"][name]) << " |";
    for (const auto& k : thresholds) {
      const auto& pc = r["ray_iou"]["per_class"];
      md << " " << (pc.contains(name) ? pct(pc[name][k]) : std::string("–")) << " |";
    }
    md << "\n";
  }
  if (r.contains("decision_sweep")) {
    md << "\nDecision sweep (a diagnostic on this split, not a choice of τ): argmax of logit - τ * log(class "
          "weight).\n\n| τ | mIoU | Non-Free | Free |\n|---|---|---|---|\n";
    for (const auto& row : r["decision_sweep"]) {
      md << "| " << row["logit_adjustment"].get<double>() << " | " << pct(row["miou"]) << " | "
         << pct(row["occupied_iou"]) << " | " << pct(row["free_iou"]) << " |\n";
    }
  }
  return md.str();
}

void write_report(const std::filesystem::path& out_dir, const nlohmann::json& report) {
  write_text_atomically(out_dir / "report.json", report.dump(2) + "\n");
  write_text_atomically(out_dir / "report.md", report_markdown(report));
}

}  // namespace cvtocc
