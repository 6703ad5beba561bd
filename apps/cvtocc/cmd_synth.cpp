// cvtocc synth: writes a synthetic dataset folder.
#include <fstream>
#include <iostream>

#include "cli_common.h"
#include "cvtocc/core/folder_lock.h"
#include "cvtocc/core/progress.h"
#include "cvtocc/synth/synthetic_dataset.h"

namespace cvtocc::cli {

void register_synth_command(CLI::App& app, const GlobalOptions& globals) {
  struct Options {
    std::string preset = "tiny";
    std::string out;
    int scenes = 0;
    int frames = 0;
    int val_scenes = 0;
    bool preview = false;
    bool force = false;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("synth", "generate a synthetic Occ3D-Waymo-style dataset (images, labels, masks)");
  cmd->add_option("--preset", opts->preset,
                  "tiny (demo data) | experiment (the world of docs/results.md) | parallax (floating objects: depth "
                  "from motion, docs/results.md §4) | waymo (paper scale) | nuscenes (6-camera 360° rig)")
      ->check(CLI::IsMember({"tiny", "experiment", "parallax", "waymo", "nuscenes"}));
  cmd->add_option("--out,-o", opts->out, "dataset folder to write")->required();
  cmd->add_option("--scenes", opts->scenes, "number of scenes; default (or 0): the preset's (tiny 32, experiment and parallax 32, waymo 4)")
      ->check(non_negative());
  cmd->add_option("--frames", opts->frames, "frames per scene at 10 Hz; default (or 0): the preset's (40; experiment and parallax 80)")
      ->check(non_negative());
  cmd->add_option("--val-scenes", opts->val_scenes,
                  "the last N scenes are val; default: the preset's with its own scene count (tiny 8, experiment and parallax 8, "
                  "others a third), a third of the scenes with any other --scenes")
      ->check(non_negative());
  cmd->add_flag("--preview", opts->preview, "also write preview/<scene>_<frame>.png for every frame; default: off");
  cmd->add_flag("--force", opts->force, "replace an existing non-empty output folder; default: refuse");
  cmd->callback([opts, &globals]() {
    synth::SynthOptions o;
    o.preset = synth::synth_preset(opts->preset);
    o.out = opts->out;
    o.scenes = opts->scenes > 0 ? opts->scenes : o.preset.scenes;
    o.frames = opts->frames > 0 ? opts->frames : o.preset.frames;
    // The preset's val count belongs to its scene count; with another --scenes a third of them are val.
    const bool preset_scenes = o.scenes == o.preset.scenes;
    o.val_scenes = opts->val_scenes > 0 ? opts->val_scenes : preset_scenes ? o.preset.val_scenes : 0;
    o.seed = globals.seed;
    o.preview = opts->preview;
    o.overwrite = opts->force;
    const FolderLock lock(o.out, "synth");  // before --force may replace the folder
    ProgressBar bar("synth " + opts->preset, static_cast<int64_t>(o.scenes) * o.frames, "frame");
    const auto stats = synth::generate_synthetic_dataset(o, [&](int64_t, int64_t) { bar.advance(); });
    bar.finish();
    std::cout << "wrote " << o.out.string() << ": " << o.scenes << " scenes x " << o.frames << " frames ("
              << stats.frames / std::max(stats.seconds, 1e-9) << " frames/s)\n";
  });
}

}  // namespace cvtocc::cli
