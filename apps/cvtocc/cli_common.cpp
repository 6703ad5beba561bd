#include "cli_common.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>

#include <nlohmann/json.hpp>
#include <c10/core/impl/DeviceGuardImplInterface.h>
#include <spdlog/spdlog.h>

#include "cvtocc/core/device.h"
#include "cvtocc/core/progress.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/distributed/local_launcher.h"

namespace cvtocc::cli {

void ConfigOptions::add_to(CLI::App* cmd, bool required) {
  auto* opt = cmd->add_option("--config,-c", file, "experiment config (YAML, may use _base_)");
  if (required) {
    opt->required();
  } else {
    opt->description("experiment config (YAML, may use _base_); default: the built-in defaults");
  }
  cmd->add_option("--set", overrides, "override a config value: key.path=value (repeatable; YAML values)")
      ->type_name("KEY=VALUE");
}

ExperimentConfig ConfigOptions::resolve() const { return load_experiment_config(file, overrides); }

void RankOptions::add_to(CLI::App* cmd, const std::string& what) {
  cmd->add_option("--nproc", nproc,
                  what + " on N data-parallel ranks of this machine, one process each (c10d: Gloo on the CPU, NCCL "
                  "on CUDA); under torchrun or srun leave it out: the ranks come from RANK, WORLD_SIZE, LOCAL_RANK, "
                  "MASTER_ADDR, MASTER_PORT; default: 1")
      ->check(in_range(1, 256));
  cmd->add_option("--dist-timeout", timeout_seconds,
                  "seconds a rank waits for the others (rendezvous, each collective) before it fails; default: 300")
      ->check(in_range(0.001, 86400));
}

RankSetup setup_ranks(const GlobalOptions& globals, const RankOptions& ranks, const std::string& command) {
  RankSetup out;
  out.device = globals.compute_device;
  if (ranks.nproc > 1 && !launched_locally()) {
    if (distributed_env_from_environment()) {
      throw usage_error(command, " --nproc ", ranks.nproc, ": WORLD_SIZE is already set (a launcher such as torchrun "
                        "started this process); leave --nproc out");
    }
    if (!distributed_available()) {
      throw usage_error(command, " --nproc ", ranks.nproc, ": this cvtocc was built without c10d's Gloo (install "
                        "libgloo-dev and rebuild)");
    }
    run_local_ranks(globals.argv, ranks.nproc, command);
    out.launcher = true;
    return out;
  }
  const auto env = distributed_env_from_environment();
  if (launched_locally() && (!env || env->world_size != ranks.nproc)) {
    throw usage_error(command, ": CVTOCC_LOCAL_LAUNCH is set but WORLD_SIZE does not match --nproc ", ranks.nproc);
  }
  if (!env || env->world_size == 1) return out;
  if (env->rank != 0) {  // rank 0 speaks for the group
    spdlog::set_level(spdlog::level::warn);
    ProgressBar::set_enabled(false);
  }
  // Local ranks share the machine: each gets its share of the cores unless --threads says otherwise, and
  // `--device cuda` (or auto) means the rank's own GPU, cuda:LOCAL_RANK.
  const char* local = std::getenv("LOCAL_WORLD_SIZE");
  if (globals.threads == 0 && local && std::atoi(local) > 1) {
    set_num_threads(std::max(1, hardware_threads() / std::atoi(local)));
  }
  if (out.device.is_cuda()) {
    if (globals.device != "cuda" && globals.device != "auto") {
      throw usage_error(command, ": --device ", globals.device, " with ", env->world_size, " ranks puts every rank "
                        "on one GPU; use --device cuda (each rank takes cuda:LOCAL_RANK)");
    }
    out.device = resolve_device("cuda:" + std::to_string(env->local_rank));
    c10::impl::getDeviceGuardImpl(c10::DeviceType::CUDA)->setDevice(out.device);  // its context on its own GPU
  }
  out.comm = std::make_unique<Communicator>(
      *env, out.device, std::chrono::milliseconds(static_cast<int64_t>(ranks.timeout_seconds * 1000)));
  return out;
}

void print_op_profile(const std::vector<OpTime>& ops, int64_t runs, int top, const char* per, nlohmann::json& json) {
  double self_total = 0;
  for (const auto& o : ops) self_total += o.self_seconds;
  const double n = static_cast<double>(runs);
  std::printf("  per-op profile (per %s; self excludes nested ops, total includes them; %.3f s of self time in all):\n",
              per, self_total / n);
  std::printf("  %-48s %8s %10s %10s %7s\n", "op", "calls", "self ms", "total ms", "self %");
  for (size_t k = 0; k < ops.size() && static_cast<int>(k) < top; ++k) {
    const auto& o = ops[k];
    std::printf("  %-48s %8.1f %10.2f %10.2f %6.1f%%\n", o.name.c_str(), static_cast<double>(o.calls) / n,
                1e3 * o.self_seconds / n, 1e3 * o.total_seconds / n, 100.0 * o.self_seconds / self_total);
    json["ops"].push_back({{"name", o.name}, {"calls", o.calls}, {"self_seconds", o.self_seconds},
                           {"total_seconds", o.total_seconds}});
  }
  json["op_profile_runs"] = runs;
}

CLI::Validator in_range(double lo, double hi, const std::string& name) {
  std::ostringstream bounds;
  bounds << "[" << lo << ", " << hi << "]";
  const std::string rule = bounds.str();
  return CLI::Validator(
      [lo, hi, rule](std::string& text) -> std::string {
        errno = 0;
        char* end = nullptr;
        const double v = std::strtod(text.c_str(), &end);
        if (end == text.c_str() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
          return "expected a number, got '" + text + "'";
        }
        return v >= lo && v <= hi ? std::string() : "must be in " + rule + ", got " + text;
      },
      name.empty() ? "in " + rule : name, "in_range");
}

CLI::Validator at_least(double lo, const std::string& name) {
  std::ostringstream bound;
  bound << lo;
  const std::string rule = ">= " + bound.str();
  return CLI::Validator(
      [lo, rule](std::string& text) -> std::string {
        errno = 0;
        char* end = nullptr;
        const double v = std::strtod(text.c_str(), &end);
        if (end == text.c_str() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
          return "expected a number, got '" + text + "'";
        }
        return v >= lo ? std::string() : "must be " + rule + ", got " + text;
      },
      name, "at_least");
}

}  // namespace cvtocc::cli
