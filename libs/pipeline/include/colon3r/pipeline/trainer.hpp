// The two training stages of the Colon3R method (METHOD.md §2-§5) in one process, as
// `colon3r train-source` and `colon3r adapt` run them and as the distributed services reproduce
// them (same sampling, same arithmetic, same order).
//
// Stage 1 (TrainSource): VGGT losses on labeled source windows, AdamW with warm-up + cosine decay,
// one window per update. Trainable: LoRA + camera, depth and point heads on a pretrained model
// (`model.weights`), or the whole network when training from scratch (`source.train_aggregator`,
// default: no weights given). Output: Theta_0, plain VGGT weights (LoRA merged).
//
// Stage 2 (Adapt): from Theta_0, LoRA (fresh adapters, B = 0) + heads; per update k, M_s source
// microbatches and one target microbatch:
//   L_k = (1/M_s) sum_v L_src^(v) + lambda_t(k) (L_cv + lambda_anc L_anc)        (Eq. 2)
// with the source terms differentiated w.r.t. {LoRA, cam, depth, point} and the target terms
// w.r.t. {LoRA, depth} only (Eq. 4); then the gate (hold K_h, sync at K_h, then q_k from S_k and
// the post-update Delta_scale) and the gated EMA of the teacher. `adaptation.mode` selects the
// baselines and ablations (colon3r_config.proto). [choice] With a from-scratch Theta_0 the
// source-only continuation trains the same LoRA + heads set as the adaptation, so that the two
// differ only by the target terms.
//
// Sampling is stateless: the window of (update k, microbatch v) is a hash of (seed, stream, k, v),
// so a resumed run draws exactly what the uninterrupted run would have drawn.
//
// Files under the run directory (config.run.dir):
//   checkpoints/<name>.state.safetensors   resumable state (student, AdamW, teacher, gate, k),
//                                          rewritten atomically every run.checkpoint_every updates
//                                          and at the end
//   checkpoints/<name>.safetensors         the final weights (plain VGGT names, LoRA merged):
//                                          loadable by `colon3r predict` and `colon3r eval`
//   logs/<name>.jsonl                      one JSON object per update (losses, lambda_t, lr, S_k,
//                                          Delta_scale, q_k, accepted, teacher version)
// where <name> is "theta0" for stage 1 and the mode for stage 2 ("source_only", "colon3r", ...).
// A run killed at any point and started again with the same configuration resumes from its last
// state file: the log is cut back to that update and continues with the same values on the CPU
// (bit for bit, with the same thread count).
#pragma once

#include <cstdint>
#include <string>

#include "colon3r/core/status.hpp"

namespace colon3r::config {
class Colon3rConfig;
}  // namespace colon3r::config

namespace colon3r::pipeline {

struct TrainOptions {
  // Stop (after writing the state file) once this update is done; 0 = run to the end. Lets a
  // test or a scheduler interrupt a run at a known point; the final weights are not written.
  int64_t stop_after = 0;
  // Continue from the state file when it exists (false: start over, overwriting it).
  bool resume = true;
  // Stage 2 only: Theta_0; empty = <run>/checkpoints/theta0.safetensors.
  std::string init_weights;
  // Stage 2 only: this process's rank among pipeline.data_parallel.ranks (`colon3r adapt
  // --rank`). Rank 0 writes the log, the state files and the weights; the others share the
  // updates' microbatches and write nothing (adaptation/data_parallel.hpp).
  int rank = 0;
};

struct TrainResult {
  std::string name;          // "theta0", "colon3r", ...
  std::string weights_path;  // final weights (empty when stopped early)
  std::string state_path;
  std::string log_path;
  int64_t updates_done = 0;  // last completed update
  int64_t resumed_from = 0;  // update of the state file it started from (0 = fresh)
  double seconds = 0;
  // Stage 2: gate statistics over k > K_h.
  int64_t accepted = 0, rejected = 0, teacher_version = 0;
  double final_loss = 0;
};

// The name of the stage-2 run of `mode` ("colon3r" also for "pixel").
std::string AdaptationRunName(const std::string& mode);

Result<TrainResult> TrainSource(const config::Colon3rConfig& config,
                                const TrainOptions& options = {});
Result<TrainResult> Adapt(const config::Colon3rConfig& config, const TrainOptions& options = {});

}  // namespace colon3r::pipeline
