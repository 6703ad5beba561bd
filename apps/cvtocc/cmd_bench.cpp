// cvtocc bench: speed (and memory) of components, one subcommand each. Figures in the README come from here.
#include <unistd.h>

#include <iostream>

#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/synth/synthetic_dataset.h"

namespace cvtocc::cli {

void register_bench_command(CLI::App& app, const GlobalOptions& globals) {
  auto* bench = app.add_subcommand("bench", "measure speed (and memory) of a component");
  bench->require_subcommand(1);
  struct Options {
    std::string preset = "tiny";
    int frames = 0;
    std::string json;
  };
  auto opts = std::make_shared<Options>();
  auto* s = bench->add_subcommand("synth", "frames/s of the synthetic generator (render, label, write)");
  s->add_option("--preset", opts->preset, "tiny | waymo | nuscenes")->check(CLI::IsMember({"tiny", "waymo", "nuscenes"}));
  s->add_option("--frames", opts->frames, "frames to generate (one scene); default: tiny 40, waymo 8")
      ->check(in_range(1, 100000));
  s->add_option("--json", opts->json, "also write the figures as JSON to this file; default: none");
  s->callback([opts, &globals]() {
    synth::SynthOptions o;
    o.preset = synth::synth_preset(opts->preset);
    o.scenes = 1;
    o.frames = opts->frames > 0 ? opts->frames : (opts->preset == "tiny" ? 40 : 8);
    o.seed = globals.seed;
    o.out = std::filesystem::temp_directory_path() / ("cvtocc-bench-synth-" + std::to_string(::getpid()));
    o.overwrite = true;
    const auto stats = synth::generate_synthetic_dataset(o);
    std::filesystem::remove_all(o.out);
    const double total = stats.seconds + stats.world_seconds;
    const double fps = static_cast<double>(stats.frames) / total;
    const BuildInfo info = build_info();
    std::cout << "bench synth --preset " << opts->preset << ": " << stats.frames << " frames in " << total
              << " s = " << fps << " frames/s (render, label and write " << stats.seconds << " s, world generation "
              << stats.world_seconds << " s); " << info.threads << " threads\n";
    if (!opts->json.empty()) {
      nlohmann::json j = {{"bench", "synth"},      {"preset", opts->preset},   {"frames", stats.frames},
                          {"seconds", total}, {"frames_per_second", fps}, {"world_seconds", stats.world_seconds},
                          {"threads", info.threads}, {"cvtocc", info.version + " " + info.commit}};
      write_text_atomically(opts->json, j.dump(1) + "\n");
    }
  });
  add_bench_network_commands(bench, globals);
  add_bench_train_command(bench, globals);
  add_bench_rayiou_command(bench, globals);
}

}  // namespace cvtocc::cli
