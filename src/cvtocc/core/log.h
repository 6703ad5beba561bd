// Logging through spdlog: one stderr logger, set up once by the app (or by a test) with a level name.
#pragma once

#include <string>

#include <spdlog/spdlog.h>

namespace cvtocc {

/// The accepted --log-level names, in increasing severity.
inline constexpr const char* kLogLevels[] = {"trace", "debug", "info", "warn", "error", "off"};

/// Parses a level name ("trace" … "off"); throws a usage Error naming the accepted values otherwise.
spdlog::level::level_enum parse_log_level(const std::string& name);

/// Makes the default spdlog logger write to stderr with a short time-stamped pattern at `level`.
void init_logging(const std::string& level = "info");

}  // namespace cvtocc
