#include "colon3r/training/schedules.hpp"

#include <cmath>

#include "colon3r/core/check.hpp"

namespace colon3r::training {
namespace {
constexpr double kPi = 3.14159265358979323846;
}  // namespace

double LearningRate(int64_t update, int64_t total_updates, double peak_lr, int64_t warmup_updates) {
  COLON3R_CHECK(total_updates >= 1) << "total_updates: expected >= 1, got " << total_updates;
  COLON3R_CHECK(update >= 1 && update <= total_updates)
      << "update: expected in [1, " << total_updates << "], got " << update;
  COLON3R_CHECK(warmup_updates >= 0) << "warmup_updates: expected >= 0, got " << warmup_updates;
  COLON3R_CHECK(std::isfinite(peak_lr) && peak_lr >= 0)
      << "peak_lr: expected finite and >= 0, got " << peak_lr;
  if (update <= warmup_updates) {
    return peak_lr * static_cast<double>(update) / static_cast<double>(warmup_updates);
  }
  // Here warmup_updates < update <= total_updates, so the denominator is >= 1.
  const double progress = static_cast<double>(update - warmup_updates) /
                          static_cast<double>(total_updates - warmup_updates);
  return peak_lr * 0.5 * (1.0 + std::cos(kPi * progress));
}

double LambdaT(int64_t update, int64_t hold_updates, double start, double end) {
  COLON3R_CHECK(update >= 1) << "update: expected >= 1, got " << update;
  COLON3R_CHECK(std::isfinite(start) && std::isfinite(end))
      << "lambda_t: expected finite start and end, got " << start << " and " << end;
  if (update >= hold_updates) return end;  // also every update when hold_updates <= 1
  const double fraction = static_cast<double>(update - 1) / static_cast<double>(hold_updates - 1);
  return start + (end - start) * fraction;
}

}  // namespace colon3r::training
