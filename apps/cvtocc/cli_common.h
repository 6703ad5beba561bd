// Pieces every subcommand shares: the global options and the --config/--set pair.
#pragma once

#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <c10/core/Device.h>

#include <nlohmann/json_fwd.hpp>

#include "cvtocc/config/experiment_config.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/op_profile.h"
#include "cvtocc/distributed/process_group.h"

namespace cvtocc::cli {

/// Global flags (before or after the subcommand).
struct GlobalOptions {
  int threads = 0;                 ///< intra-op threads; 0 = all cores
  std::string log_level = "info";  ///< trace | debug | info | warn | error | off
  uint64_t seed = 0;               ///< seed of every random generator a command uses
  std::string device = "cpu";      ///< --device as given: cpu | cuda | cuda:N | auto
  c10::Device compute_device{c10::kCPU};  ///< --device resolved (core/device.h), before any callback runs
  bool version = false;
  std::vector<std::string> argv;   ///< the command line as given (argv[0] first): what --nproc starts per rank
};

/// --config FILE and repeated --set key=value.
struct ConfigOptions {
  std::string file;
  std::vector<std::string> overrides;

  /// Adds both options to `cmd`; `required` makes --config mandatory.
  void add_to(CLI::App* cmd, bool required);
  /// Loads and resolves the experiment config (input Errors name the file and key).
  ExperimentConfig resolve() const;
};

/// The ranks of a data-parallel command (train, eval, bench train): --nproc N and --dist-timeout.
struct RankOptions {
  int nproc = 1;
  double timeout_seconds = 300;
  /// Adds both options to `cmd`.
  void add_to(CLI::App* cmd, const std::string& what);
};

/// What this process is in a data-parallel command.
struct RankSetup {
  bool launcher = false;                ///< it started --nproc local ranks, which did the work: return
  std::unique_ptr<Communicator> comm;   ///< its rank's group (null: one process)
  c10::Device device{c10::kCPU};        ///< --device, or cuda:LOCAL_RANK for `cuda`/`auto` on a rank
};

/// Starts `nproc` local ranks of this command line (and returns with launcher set once they all succeeded), or
/// joins the group the torchrun variables describe, or is one process. Ranks other than 0 log warnings only,
/// and local ranks share the cores unless --threads says otherwise.
RankSetup setup_ranks(const GlobalOptions& globals, const RankOptions& ranks, const std::string& command);

/// Numeric option checks with one-line messages ("--threads: must be >= 0, got -5"); CLI11's own
/// NonNegativeNumber and PositiveNumber print their open upper bound as a 309-digit number.
/// `name` is what --help shows after the type (INT:NONNEGATIVE).
CLI::Validator at_least(double lo, const std::string& name);
/// A number in [lo, hi] ("--nproc: must be in [1, 256], got 0"); `name` defaults to "in [lo, hi]".
CLI::Validator in_range(double lo, double hi, const std::string& name = "");
inline CLI::Validator non_negative() { return at_least(0, "NONNEGATIVE"); }
inline CLI::Validator positive() { return at_least(1, "POSITIVE"); }

/// Prints the `top` ops of a bench's per-op profile (per `runs` timed runs: calls, self and total ms, share of
/// all self time) and appends them to json["ops"].
void print_op_profile(const std::vector<OpTime>& ops, int64_t runs, int top, const char* per, nlohmann::json& json);

/// A subcommand registers itself on the app and runs from the callback it sets; `globals` is filled by the
/// time the callback runs.
using Registrar = void (*)(CLI::App& app, const GlobalOptions& globals);

void register_config_command(CLI::App& app, const GlobalOptions& globals);
void register_inspect_data_command(CLI::App& app, const GlobalOptions& globals);
void register_synth_command(CLI::App& app, const GlobalOptions& globals);
void register_bench_command(CLI::App& app, const GlobalOptions& globals);
/// bench model and bench cost-volume, added under the bench subcommand.
void add_bench_network_commands(CLI::App* bench, const GlobalOptions& globals);
/// bench train, added under the bench subcommand.
void add_bench_train_command(CLI::App* bench, const GlobalOptions& globals);
/// bench rayiou, added under the bench subcommand.
void add_bench_rayiou_command(CLI::App* bench, const GlobalOptions& globals);
void register_inspect_model_command(CLI::App& app, const GlobalOptions& globals);
void register_run_module_command(CLI::App& app, const GlobalOptions& globals);
void register_train_command(CLI::App& app, const GlobalOptions& globals);
void register_eval_command(CLI::App& app, const GlobalOptions& globals);
void register_infer_command(CLI::App& app, const GlobalOptions& globals);
void register_inspect_history_command(CLI::App& app, const GlobalOptions& globals);
void register_baseline_command(CLI::App& app, const GlobalOptions& globals);
void register_render_command(CLI::App& app, const GlobalOptions& globals);
void register_view_command(CLI::App& app, const GlobalOptions& globals);
void register_experiment_command(CLI::App& app, const GlobalOptions& globals);

}  // namespace cvtocc::cli
