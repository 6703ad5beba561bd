// cvtocc render: PNG pictures of one frame (BEV class maps of GT and prediction with a legend, 3-D voxel views,
// the camera images) and the training curves of a JSONL log.
#include <cstdio>

#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include "cli_common.h"
#include "cvtocc/data/image_pipeline.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/infer/prediction_files.h"
#include "cvtocc/viz/renders.h"

namespace cvtocc::cli {

namespace {
cv::Mat side_by_side(const std::vector<cv::Mat>& panels) {
  int h = 0;
  for (const auto& p : panels) h = std::max(h, p.rows);
  std::vector<cv::Mat> padded;
  for (const auto& p : panels) {
    cv::Mat q(h, p.cols + 8, CV_8UC3, cv::Scalar(255, 255, 255));
    p.copyTo(q(cv::Rect(0, 0, p.cols, p.rows)));
    padded.push_back(q);
  }
  cv::Mat out;
  cv::hconcat(padded, out);
  return out;
}
}  // namespace

void register_render_command(CLI::App& app, const GlobalOptions& /*globals*/) {
  struct Options {
    ConfigOptions config;
    std::string data, pred_dir, scene, log, out;
    int64_t frame = -1;
    int scale = 0;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("render", "PNG pictures: BEV maps (GT | prediction), voxel views, cameras, training curves");
  opts->config.add_to(cmd, false);
  cmd->add_option("-d,--data", opts->data, "dataset folder (manifest.json); needed for frame pictures");
  cmd->add_option("-p,--pred-dir", opts->pred_dir, "prediction folder (<scene>/<frame>.npz); default: GT only");
  cmd->add_option("--scene", opts->scene, "scene to show; default: the first scene of eval.split");
  cmd->add_option("--frame", opts->frame, "frame index within the scene; default: the middle frame")
      ->check(non_negative());
  cmd->add_option("--log", opts->log, "training JSONL log (train.jsonl) to plot; default: none");
  cmd->add_option("--scale", opts->scale, "BEV pixels per cell; default: 0 (about 400 pixels per map)")
      ->check(in_range(0, 64));
  cmd->add_option("-o,--out", opts->out, "folder for the PNG files")->required();
  cmd->callback([opts]() {
    if (opts->data.empty() && opts->log.empty()) throw usage_error("render: give --data (frame pictures) and/or --log (curves)");
    const ExperimentConfig cfg = opts->config.resolve();
    std::vector<std::string> written;
    if (!opts->data.empty()) {
      const Manifest m = load_manifest(opts->data);
      const Scene* scene = nullptr;
      if (opts->scene.empty()) {
        const auto scenes = m.scenes_of(cfg.eval.split);
        if (scenes.empty()) throw input_error(opts->data, ": split '", cfg.eval.split, "' has no scenes (give --scene)");
        scene = scenes.front();
      } else {
        scene = &m.scene(opts->scene);
      }
      if (scene->frames.empty()) throw input_error(opts->data, ": scene '", scene->name, "' has no frames");
      const Frame* frame = nullptr;
      const int64_t want = opts->frame >= 0 ? opts->frame : scene->frames[scene->frames.size() / 2].index;
      for (const auto& f : scene->frames) {
        if (f.index == want) frame = &f;
      }
      if (!frame) throw usage_error("--frame: scene '", scene->name, "' has no frame ", want);
      const VoxelGrid grid(m.grid);
      const int64_t C = static_cast<int64_t>(m.classes.size());
      const auto palette = class_palette(m.label_format, C);
      const int scale = opts->scale > 0 ? opts->scale : std::max<int>(1, static_cast<int>(400 / grid.size_x()));
      char tag[64];
      std::snprintf(tag, sizeof(tag), "%s_%03lld", scene->name.c_str(), static_cast<long long>(frame->index));
      const auto out = std::filesystem::path(opts->out);

      std::vector<cv::Mat> images;
      for (const auto& cam : frame->cameras) images.push_back(read_bgr_image(m.resolve(cam.image)));
      write_png(out / (std::string("cameras_") + tag + ".png"), render_cameras(images, m.cameras, 160));
      written.push_back((out / (std::string("cameras_") + tag + ".png")).string());

      torch::Tensor gt, valid, pred;
      if (!frame->label.empty()) {
        const auto l = read_occ_labels(m.resolve(frame->label), m.label_format, grid.dims(), C, cfg.data.masks);
        gt = l.semantics;
        valid = l.valid;
      }
      if (!opts->pred_dir.empty()) pred = read_prediction(prediction_path(opts->pred_dir, scene->name, frame->index), grid.dims(), C);
      std::vector<cv::Mat> bev, vox;
      if (gt.defined()) {
        bev.push_back(titled(render_bev(gt, valid, m.free_label, palette, scale), "ground truth (camera-visible)"));
        vox.push_back(titled(render_voxels(gt, valid, m.free_label, palette, 520), "ground truth"));
      }
      if (pred.defined()) {
        bev.push_back(titled(render_bev(pred, valid, m.free_label, palette, scale), "prediction (same mask)"));
        vox.push_back(titled(render_voxels(pred, valid, m.free_label, palette, 520), "prediction"));
      }
      if (!bev.empty()) {
        bev.push_back(render_legend(m.classes, palette, bev.front().rows));
        write_png(out / (std::string("bev_") + tag + ".png"), side_by_side(bev));
        written.push_back((out / (std::string("bev_") + tag + ".png")).string());
        write_png(out / (std::string("voxels_") + tag + ".png"), side_by_side(vox));
        written.push_back((out / (std::string("voxels_") + tag + ".png")).string());
      }
    }
    if (!opts->log.empty()) {
      const auto path = std::filesystem::path(opts->out) / "training_curves.png";
      write_png(path, render_training_curves(opts->log, {"loss", "loss_occ", "loss_refine"}, 720, 360));
      written.push_back(path.string());
    }
    for (const auto& w : written) std::printf("wrote %s\n", w.c_str());
  });
}

}  // namespace cvtocc::cli
