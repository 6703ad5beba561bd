// cvtocc view: a self-contained 3-D viewer folder (index.html + three.js) for a scene's ground truth and predictions.
#include <cstdio>

#include "cli_common.h"
#include "cvtocc/viz/web_viewer.h"

namespace cvtocc::cli {

void register_view_command(CLI::App& app, const GlobalOptions& /*globals*/) {
  struct Options {
    ConfigOptions config;
    std::string data, pred_dir, out, scene, method;
    int64_t frames = 50;
    bool no_images = false, force = false;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand(
      "view", "a 3-D viewer in the browser: OUT/index.html, ground truth beside prediction");
  opts->config.add_to(cmd, false);
  cmd->add_option("-d,--data", opts->data, "dataset folder (manifest.json)")->required();
  cmd->add_option("-p,--pred-dir", opts->pred_dir, "prediction folder (<scene>/<frame>.npz); default: ground truth only");
  cmd->add_option("-o,--out", opts->out, "viewer folder to write (opens from the file system)")->required();
  cmd->add_option("--scene", opts->scene, "scene to show; default: the first scene of eval.split");
  cmd->add_option("--frames", opts->frames, "show the scene's first this many frames in time order (each adds its voxels to data.js); 0 = all; "
                  "default: 50")
      ->check(non_negative());
  cmd->add_option("--method", opts->method, "a name for the prediction shown in the page; default: none");
  cmd->add_flag("--no-images", opts->no_images, "leave the camera images out; default: copy them");
  cmd->add_flag("--force", opts->force, "replace an existing OUT; default: refuse");
  cmd->callback([opts]() {
    const ExperimentConfig cfg = opts->config.resolve();
    ViewerOptions v;
    v.data = opts->data;
    v.pred_dir = opts->pred_dir;
    v.out = opts->out;
    v.scene = opts->scene;
    v.split = cfg.eval.split;
    v.max_frames = opts->frames;
    v.method = opts->method;
    v.masks = cfg.data.masks;
    v.images = !opts->no_images;
    v.overwrite = opts->force;
    const auto s = write_viewer(v);
    std::printf("wrote %s/index.html: scene %s, %lld frames, %lld ground-truth and %lld predicted voxels (data.js "
                "%.1f MB); open it in a browser\n",
                opts->out.c_str(), s.scene.c_str(), static_cast<long long>(s.frames),
                static_cast<long long>(s.gt_voxels), static_cast<long long>(s.pred_voxels), s.bytes / 1e6);
  });
}

}  // namespace cvtocc::cli
