// cvtocc: one binary, one subcommand per feature. This file owns the global flags and the single place where
// errors are caught: one line on stderr, exit code 2 for usage errors and 1 for everything else.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>

#include <c10/util/Exception.h>
#include <torch/utils.h>

#include "cli_common.h"
#include "cvtocc/core/device.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/large_tensor.h"
#include "cvtocc/core/log.h"
#include "cvtocc/core/runtime.h"

namespace {

constexpr cvtocc::cli::Registrar kCommands[] = {
    cvtocc::cli::register_config_command,
    cvtocc::cli::register_inspect_data_command,
    cvtocc::cli::register_synth_command,
    cvtocc::cli::register_bench_command,
    cvtocc::cli::register_inspect_model_command,
    cvtocc::cli::register_inspect_history_command,
    cvtocc::cli::register_run_module_command,
    cvtocc::cli::register_train_command,
    cvtocc::cli::register_eval_command,
    cvtocc::cli::register_infer_command,
    cvtocc::cli::register_baseline_command,
    cvtocc::cli::register_render_command,
    cvtocc::cli::register_view_command,
    cvtocc::cli::register_experiment_command,
};

// std::filesystem's "filesystem error: cannot create directories: No such file or directory [p]" as our line:
// the path first, then what failed and why ("p: cannot create directories (No such file or directory)").
std::string filesystem_error_line(const std::filesystem::filesystem_error& e) {
  std::string what = e.what();
  const std::string prefix = "filesystem error: ";
  if (what.rfind(prefix, 0) == 0) what.erase(0, prefix.size());
  const auto bracket = what.find(" [");
  if (bracket != std::string::npos) what.erase(bracket);  // the paths, named below
  const std::string reason = e.code().message();
  const auto tail = what.rfind(": " + reason);
  if (!reason.empty() && tail != std::string::npos && tail + 2 + reason.size() == what.size()) what.erase(tail);
  std::string paths = e.path1().string();
  if (!e.path2().empty()) paths += " -> " + e.path2().string();
  return (paths.empty() ? std::string() : paths + ": ") + what + (reason.empty() ? "" : " (" + reason + ")");
}

int run(int argc, char** argv) {
  using namespace cvtocc;
  keep_freed_memory_in_heap();
  cli::GlobalOptions globals;
  globals.argv.assign(argv, argv + argc);
  CLI::App app{"cvtocc: camera-only 3D occupancy prediction with cost-volume temporal fusion (CVT-Occ)", "cvtocc"};
  app.option_defaults()->always_capture_default();
  app.fallthrough();
  app.add_option("--threads", globals.threads,
                 "intra-op threads; 0 = all cores (" + std::to_string(hardware_threads()) + " here)")
      ->check(cli::in_range(0, 1024, "INT in [0, 1024]"));
  app.add_option("--log-level", globals.log_level, "trace | debug | info | warn | error | off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}));
  app.add_option("--seed", globals.seed, "seed of every random generator");
  app.add_option("--device", globals.device,
                 "where to compute: cpu | cuda | cuda:N | auto (CUDA where built and present)");
  int64_t block_cache_mib = LargeBlockAllocatorOptions{}.cache_bytes >> 20;
  app.add_option("--cpu-block-cache", block_cache_mib,
                 "MiB of freed CPU blocks (32 MiB and up) kept on huge pages; 0 = LibTorch's allocator")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 20));
  app.add_flag("--version", globals.version, "print the build (version, commit, LibTorch, CUDA, threads, BLAS)")
      ->capture_default_str();

  // Global state is set up before any subcommand callback runs.
  app.parse_complete_callback([&globals, &block_cache_mib]() {
    if (block_cache_mib > 0) {
      LargeBlockAllocatorOptions o;
      o.cache_bytes = block_cache_mib << 20;
      install_large_block_allocator(o);
    }
    init_logging(globals.log_level);
    set_num_threads(globals.threads);
    torch::manual_seed(globals.seed);
    globals.compute_device = resolve_device(globals.device);
  });
  for (auto reg : kCommands) reg(app, globals);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "cvtocc: error: %s (see cvtocc --help)\n", e.what());
    return 2;
  }
  if (globals.version) {
    std::cout << build_report() << "device: " << device_name(globals.compute_device) << " (--device "
              << globals.device << ")\n";
    return 0;
  }
  if (app.get_subcommands().empty()) {
    std::cerr << app.help();
    std::fprintf(stderr, "cvtocc: error: a subcommand is required\n");
    return 2;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const cvtocc::Error& e) {
    // A stop on a signal is not a failure: its state is saved and the same command continues it.
    std::fprintf(stderr, "cvtocc: %s: %s\n", e.kind() == cvtocc::ErrorKind::Stopped ? "stopped" : "error", e.what());
    return e.exit_code();
  } catch (const c10::Error& e) {
    std::string msg = e.what_without_backtrace();
    for (char& ch : msg) {
      if (ch == '\n') ch = ' ';
    }
    std::fprintf(stderr, "cvtocc: error: %s\n", msg.c_str());
    return 1;
  } catch (const std::filesystem::filesystem_error& e) {
    std::fprintf(stderr, "cvtocc: error: %s\n", filesystem_error_line(e).c_str());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cvtocc: error: %s\n", e.what());
    return 1;
  }
}
