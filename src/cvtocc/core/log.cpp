#include "cvtocc/core/log.h"

#include <spdlog/sinks/stdout_color_sinks.h>

#include "cvtocc/core/error.h"

namespace cvtocc {

spdlog::level::level_enum parse_log_level(const std::string& name) {
  static const std::pair<const char*, spdlog::level::level_enum> table[] = {
      {"trace", spdlog::level::trace}, {"debug", spdlog::level::debug}, {"info", spdlog::level::info},
      {"warn", spdlog::level::warn},   {"error", spdlog::level::err},   {"off", spdlog::level::off}};
  for (const auto& [key, level] : table) {
    if (name == key) return level;
  }
  throw usage_error("--log-level: expected one of trace, debug, info, warn, error, off, got '", name, "'");
}

void init_logging(const std::string& level) {
  const auto parsed = parse_log_level(level);
  spdlog::drop("cvtocc");
  auto logger = spdlog::stderr_color_mt("cvtocc");
  logger->set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
  logger->set_level(parsed);
  spdlog::set_default_logger(logger);
}

}  // namespace cvtocc
