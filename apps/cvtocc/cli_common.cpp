#include "cli_common.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>

#include <nlohmann/json.hpp>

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
