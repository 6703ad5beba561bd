// cvtocc run-module: the parity harness. Runs one stage of the network on named tensors from a safetensors
// file and writes the named outputs (docs/parity.md).
#include <iostream>

#include <torch/torch.h>

#include "cli_common.h"
#include "cvtocc/core/log.h"
#include "cvtocc/data/safetensors.h"
#include "cvtocc/parity/stage_runner.h"

namespace cvtocc::cli {

void register_run_module_command(CLI::App& app, const GlobalOptions& globals) {
  struct Options {
    ConfigOptions config;
    std::string module, inputs, weights, out;
    bool grad = false, train = false;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("run-module", "run one network stage on named tensors (the parity harness; see docs/parity.md)");
  opts->config.add_to(cmd, true);
  std::string stages;
  for (const auto& s : stage_names()) stages += (stages.empty() ? "" : ", ") + s;
  cmd->add_option("--module,-m", opts->module, "stage: " + stages)->required()->check(CLI::IsMember(stage_names()));
  cmd->add_option("--inputs,-i", opts->inputs, "input tensors (.safetensors) named as docs/parity.md lists")->required();
  cmd->add_option("--weights,-w", opts->weights,
                  "weights (.safetensors) keyed by the stage's own names; default: none (the config's init, seeded by --seed)");
  cmd->add_option("--out,-o", opts->out, "output tensors (.safetensors, written atomically)")->required();
  cmd->add_flag("--grad", opts->grad, "also write gradients of the sum of outputs w.r.t. inputs and parameters; default: off");
  cmd->add_flag("--train", opts->train, "run in train mode (dropout, batch statistics); default: eval mode");
  cmd->callback([opts, &globals]() {
    const ExperimentConfig cfg = opts->config.resolve();
    const auto inputs = load_safetensors(opts->inputs).tensors;
    NamedTensors weights;
    if (!opts->weights.empty()) weights = load_safetensors(opts->weights).tensors;
    torch::manual_seed(globals.seed);
    StageRunOptions ro;
    ro.grad = opts->grad;
    ro.train = opts->train;
    ro.device = globals.compute_device;
    const auto out = run_stage(cfg, opts->module, inputs, opts->inputs, weights, opts->weights, ro);
    save_safetensors(opts->out, out, {{"stage", opts->module}, {"config", opts->config.file}});
    for (const auto& [k, v] : out) std::cout << k << ' ' << v.sizes() << ' ' << v.scalar_type() << '\n';
    spdlog::info("run-module {}: {} tensors -> {}", opts->module, out.size(), opts->out);
  });
}

}  // namespace cvtocc::cli
