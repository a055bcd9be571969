#include "colon3r/core/logging.hpp"

#include <spdlog/sinks/stdout_color_sinks.h>

#include <cstdlib>
#include <mutex>

namespace colon3r {
namespace {

std::mutex& Mutex() {
  static std::mutex mutex;
  return mutex;
}

spdlog::sink_ptr SharedSink() {
  static spdlog::sink_ptr sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
  return sink;
}

// Before InitLogging runs, COLON3R_LOG_LEVEL (when valid) already applies, so that a library used
// without a service main still honours it.
spdlog::level::level_enum& CurrentLevel() {
  static spdlog::level::level_enum level = [] {
    const char* env = std::getenv("COLON3R_LOG_LEVEL");
    if (env == nullptr) return spdlog::level::info;
    auto parsed = ParseLogLevel(env);
    return parsed.ok() ? *parsed : spdlog::level::info;
  }();
  return level;
}

constexpr const char* kPattern = "%Y-%m-%d %H:%M:%S.%e [%n] [%l] %v";

}  // namespace

Result<spdlog::level::level_enum> ParseLogLevel(std::string_view name) {
  static constexpr std::pair<std::string_view, spdlog::level::level_enum> kLevels[] = {
      {"trace", spdlog::level::trace}, {"debug", spdlog::level::debug},
      {"info", spdlog::level::info},   {"warn", spdlog::level::warn},
      {"warning", spdlog::level::warn}, {"error", spdlog::level::err},
      {"critical", spdlog::level::critical}, {"off", spdlog::level::off}};
  for (const auto& [key, level] : kLevels) {
    if (name == key) return level;
  }
  return InvalidArgumentError("log level '" + std::string(name) +
                              "': expected one of trace, debug, info, warn, error, critical, off");
}

Status InitLogging(std::string_view configured_level) {
  spdlog::level::level_enum level = spdlog::level::info;
  if (!configured_level.empty()) {
    ASSIGN_OR_RETURN(level, ParseLogLevel(configured_level));
  }
  if (const char* env = std::getenv("COLON3R_LOG_LEVEL"); env != nullptr && *env != '\0') {
    auto parsed = ParseLogLevel(env);
    if (!parsed.ok()) return parsed.status().WithContext("environment COLON3R_LOG_LEVEL");
    level = *parsed;
  }
  std::lock_guard<std::mutex> lock(Mutex());
  CurrentLevel() = level;
  spdlog::set_level(level);
  spdlog::apply_all([level](const std::shared_ptr<spdlog::logger>& logger) {
    logger->set_level(level);
  });
  return OkStatus();
}

std::shared_ptr<spdlog::logger> GetLogger(const std::string& name) {
  std::lock_guard<std::mutex> lock(Mutex());
  if (auto existing = spdlog::get(name)) return existing;
  auto logger = std::make_shared<spdlog::logger>(name, SharedSink());
  logger->set_pattern(kPattern);
  logger->set_level(CurrentLevel());
  logger->flush_on(spdlog::level::warn);
  spdlog::register_logger(logger);
  return logger;
}

}  // namespace colon3r
