// Per-update schedules of stage 2 (METHOD.md §3): the learning rate (linear warm-up, then cosine
// decay) and the target-loss weight lambda_t(k) of Eq. 2.
//
// Updates are counted from 1: update k is the k-th optimiser step (k = 1..total). Both functions
// are pure; out-of-range arguments are programmer errors and abort through COLON3R_CHECK with the
// values seen.
#pragma once

#include <cstdint>

namespace colon3r::training {

// Learning rate of update `update` (1-based) of `total_updates`, OptimizerConfig (METHOD.md §3:
// peak 2e-5, 100 warm-up updates, cosine decay):
//   update <= warmup:  peak_lr * update / warmup   (linear warm-up, the peak at update == warmup)
//   update >  warmup:  peak_lr * 0.5 * (1 + cos(pi * (update - warmup) / (total - warmup)))
// which reaches 0 at update == total_updates (half of the peak midway through the decay).
// warmup_updates == 0: no warm-up, the decay starts at update 1 (just below the peak).
// warmup_updates >= total_updates: pure warm-up, peak_lr * update / warmup_updates for every
// update (the peak is reached only when warmup == total, at the last update; no decay).
// Requires 1 <= update <= total_updates, warmup_updates >= 0, peak_lr finite and >= 0.
double LearningRate(int64_t update, int64_t total_updates, double peak_lr, int64_t warmup_updates);

// lambda_t(k) of Eq. 2: linear from `start` at update 1 to `end` at update == hold_updates (K_h),
// then `end` (METHOD.md §3: 0.025 -> 0.5 over the first K_h = 500 updates):
//   lambda_t(k) = start + (end - start) * (k - 1) / (K_h - 1)   for k < K_h,   end   for k >= K_h.
// hold_updates <= 1: `end` from the first update. Requires update >= 1, start and end finite.
double LambdaT(int64_t update, int64_t hold_updates, double start, double end);

}  // namespace colon3r::training
