// VGGT (facebookresearch/vggt, VGGT.md) in LibTorch: aggregator + camera head + depth and point
// DPT heads, parameters under the official state-dict names (aggregator.*, camera_head.*,
// depth_head.*, point_head.*). The track head is not ported: its checkpoint tensors are kept
// aside unchanged (kept_tensors()) so that a save writes them back.
//
//   ASSIGN_OR_RETURN(std::shared_ptr<Vggt> model, LoadVggt(path, at::kFloat));  // checkpoint.hpp
//   model->eval();
//   ASSIGN_OR_RETURN(VggtOutput out, model->Forward(images));  // images [B,S,3,H,W] in [0,1]
//
// Precision: the whole network runs in the dtype of its parameters (model->to(at::kDouble)
// or at::kFloat); CPU and CUDA. Eval and training mode compute the same (no dropout).
#pragma once

#include <ATen/ATen.h>
#include <torch/nn/module.h>

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/model/aggregator.hpp"
#include "colon3r/model/camera_head.hpp"
#include "colon3r/model/dpt_head.hpp"
#include "colon3r/model/vggt_config.hpp"

namespace colon3r::model {

// Official output names and shapes (VGGT.md §1). Heads that were not run leave their
// tensors undefined.
struct VggtOutput {
  at::Tensor pose_enc;                    // [B,S,9] last camera iteration, absT_quaR_FoV
  std::vector<at::Tensor> pose_enc_list;  // 4 x [B,S,9], every iteration (activated)
  at::Tensor depth;                       // [B,S,H,W,1] z in each camera frame (> 0)
  at::Tensor depth_conf;                  // [B,S,H,W] > 1
  at::Tensor world_points;                // [B,S,H,W,3] in the first camera's frame
  at::Tensor world_points_conf;           // [B,S,H,W] > 1
  at::Tensor extrinsics;                  // [B,S,3,4] world-to-camera [R|t] from pose_enc
  at::Tensor intrinsics;                  // [B,S,3,3] pixels, from pose_enc and H x W
  at::Tensor aggregated_tokens_last;      // [B,S,P,2C] last [frame|global] concatenation
};

struct VggtForwardOptions {
  bool camera = true;
  bool depth = true;
  bool points = true;
  int64_t camera_iterations = CameraHead::kDefaultIterations;
  // Mixed precision as the official inference runs it (VGGT.md §8): the aggregator under CUDA
  // autocast in this dtype (at::kBFloat16 or at::kHalf), the heads with autocast disabled in the
  // parameters' dtype (float32). Needs the model on CUDA; nullopt = everything in the parameters'
  // dtype.
  std::optional<at::ScalarType> autocast_dtype;
  // With autocast_dtype: the two DPT heads under autocast too (their convolutions, upsampling
  // and element-wise work in that dtype; outputs float32), the camera head still float32. Not
  // the official numerics (heads float32): run.precision "bf16-heads", within the bound of
  // CudaTrainingGraph.Bf16HeadsGradientsStayNearTheOfficialAutocastOutsideTheCoarseFusion.
  bool autocast_dpt_heads = false;
  // Activation checkpointing of the aggregator's frame and global blocks (Aggregator::Forward):
  // acts only with autograd on; values and gradients unchanged.
  bool activation_checkpointing = false;
};

// Inference precisions (bench-predict, predict, live mapping), from a float32 model:
//   kFloat32       every module in float32 (the reference for the others' error bounds);
//   kAutocastBf16  the official inference: float32 weights, aggregator under bf16 autocast
//                  (every weight cast on every forward), heads float32;
//   kBf16          aggregator weights cast to bf16 once, no autocast; camera and DPT heads
//                  float32 (their inputs cast at the boundary);
//   kBf16Heads     as kBf16, and the DPT heads in bf16 too (activations and outputs float32);
//                  the camera head stays float32 (its iterative refinement is small and
//                  precision-sensitive).
enum class InferencePrecision { kFloat32, kAutocastBf16, kBf16, kBf16Heads };
// "f32", "autocast", "bf16", "bf16-heads".
const char* InferencePrecisionName(InferencePrecision precision);
Result<InferencePrecision> ParseInferencePrecision(const std::string& name);

class Vggt : public torch::nn::Module {
 public:
  static constexpr double kInitialFieldOfViewRadians = 1.5707963267948966;  // 90 degrees

  // Builds the network for a valid `config` (COLON3R_CHECKs Validate()) with parameters
  // allocated by `options` (float32 CPU by default; the meta device gives shapes only) and
  // UNINITIALISED: call ResetParameters(seed) or load weights (checkpoint.hpp).
  explicit Vggt(const VggtConfig& config, const at::TensorOptions& options = {});

  // Deterministic random initialisation (PyTorch defaults, DINO trunc-normal linears,
  // LayerScale 1.0 / 0.01, near-zero tokens) for training from scratch; the camera head starts at
  // a field of view of kInitialFieldOfViewRadians (CameraHead::SetInitialFieldOfView).
  void ResetParameters(uint64_t seed);

  // Casts the modules of a float32 model for `precision` and sets `options->autocast_dtype`
  // to match; FailedPrecondition unless the model is float32 and, for the reduced precisions,
  // on CUDA. One-way: a bf16 module is not cast back.
  // With bf16 / bf16-heads and COLON3R_FOLD_LAYER_SCALE on, it first folds the aggregator's
  // LayerScale into the linears before it (FoldLayerScale), in float32, before the cast.
  Status SetInferencePrecision(InferencePrecision precision, VggtForwardOptions* options);
  // Folds the LayerScale of every aggregator block (DINO, frame, global) into the attention's
  // proj and the MLP's fc2 (LayerScale::FoldInto): the same function up to rounding, one
  // element-wise pass less per sublayer. For inference; one-way. The camera head's trunk (float32,
  // a few tokens) keeps its LayerScale.
  void FoldLayerScale();

  // images: [B,S,3,H,W] or [S,3,H,W] (B = 1), RGB in [0,1], floating (converted to the
  // aggregator's dtype and device; the aggregated tokens to each head's dtype), H and W
  // multiples of patch_size, S >= 1. Outputs are float32 when the heads are bf16.
  // InvalidArgument names the violated constraint; c10::Error becomes Internal.
  Result<VggtOutput> Forward(const at::Tensor& images, const VggtForwardOptions& options = {});

  const VggtConfig& config() const { return config_; }
  Aggregator& aggregator() const { return *aggregator_; }
  CameraHead& camera_head() const { return *camera_head_; }
  DptHead& depth_head() const { return *depth_head_; }
  DptHead& point_head() const { return *point_head_; }
  at::ScalarType dtype() const;

  // Checkpoint tensors that the port does not use (track_head.*), unchanged (file dtype).
  const std::map<std::string, at::Tensor>& kept_tensors() const { return kept_tensors_; }
  void set_kept_tensors(std::map<std::string, at::Tensor> tensors) {
    kept_tensors_ = std::move(tensors);
  }

 private:
  VggtConfig config_;
  std::shared_ptr<Aggregator> aggregator_;
  std::shared_ptr<CameraHead> camera_head_;
  std::shared_ptr<DptHead> depth_head_;
  std::shared_ptr<DptHead> point_head_;
  std::map<std::string, at::Tensor> kept_tensors_;
};

// Without autograd on CUDA, Vggt::Forward runs its three heads (camera, depth, points) on three
// streams at once (colon3r::RunConcurrently): each head alone leaves SMs idle at few frames. The
// results are those of the serial order (no head reads another's output; GPU-tested on an H100,
// eager and graph-replayed). On by default since measured (PERF.md, 2026-12-24: -1.8 ms of 20.6
// at 1 frame); off with COLON3R_CONCURRENT_HEADS=off (or 0); process-wide, for the A/B and the
// GPU tests.
void SetConcurrentHeads(bool enabled);
bool ConcurrentHeadsEnabled();
// Whether SetInferencePrecision folds the aggregator's LayerScale (Vggt::FoldLayerScale) for the
// bf16 precisions: -4.3 ms of 111.7 at 8 frames on an H100, but the pose encoding's error against
// float32 grew with it (vggt.cpp): off unless COLON3R_FOLD_LAYER_SCALE=on (or 1). Process-wide.
void SetFoldLayerScale(bool enabled);
bool FoldLayerScaleEnabled();
// The same with autograd on (a training forward; COLON3R_CONCURRENT_HEADS on too): autograd
// runs each head's backward on its forward's stream, so the heads' backward overlaps as well;
// every backward of such a forward goes through model::Gradients, which joins the side streams.
// Equal to the serial order up to the float rounding of the backward's atomics (GPU test
// CudaTrainingGraph.ConcurrentTrainingHeadsEqualTheSerialOrder). On by default since measured
// (-8.2 ms of 52.5 per `small` update on an H100); off with COLON3R_CONCURRENT_TRAINING_HEADS=off.
void SetConcurrentTrainingHeads(bool enabled);
bool ConcurrentTrainingHeadsEnabled();

// A validated config -> a randomly initialised float32 CPU model (seeded).
Result<std::shared_ptr<Vggt>> CreateVggt(const VggtConfig& config, uint64_t seed);

}  // namespace colon3r::model
