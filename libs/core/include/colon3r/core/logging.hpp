// Logging set-up: one named spdlog logger per service or library ("teacher", "gate", "metrics"),
// all writing to stderr with the pattern
//   2026-12-12 19:30:01.123 [gate] [info] update=512 q=1 S=0.31 dscale=0.04
// so that logs stay greppable by logger and key=value. Never log patient frames or identifiers.
#pragma once

#include <spdlog/spdlog.h>

#include <memory>
#include <string>
#include <string_view>

#include "colon3r/core/status.hpp"

namespace colon3r {

// Parses "trace", "debug", "info", "warn", "error", "critical", "off".
Result<spdlog::level::level_enum> ParseLogLevel(std::string_view name);

// Sets the level of every Colon3R logger (existing and future). `configured_level` is the level
// from the configuration ("" = info); the environment variable COLON3R_LOG_LEVEL, when set,
// overrides it. An unknown level name is an InvalidArgument error naming its source.
Status InitLogging(std::string_view configured_level = "");

// The logger called `name`, created on first use with the shared sink and the current level.
// Thread-safe.
std::shared_ptr<spdlog::logger> GetLogger(const std::string& name);

}  // namespace colon3r
