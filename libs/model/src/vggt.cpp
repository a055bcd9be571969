#include "colon3r/model/vggt.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <atomic>
#include <functional>
#include <optional>
#include <sstream>
#include <utility>
#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/core/switches.hpp"
#include "colon3r/geometry/pose_encoding.hpp"
#include "colon3r/model/layers.hpp"
#include "colon3r/tensor/torch_compat.hpp"

namespace colon3r::model {
namespace {

std::string SizesString(const at::Tensor& t) {
  std::ostringstream os;
  os << t.sizes();
  return os.str();
}

Status CheckImages(const at::Tensor& images, int64_t patch_size) {
  if (!images.defined()) return InvalidArgumentError("VGGT images: undefined tensor");
  if (images.dim() != 4 && images.dim() != 5) {
    return InvalidArgumentError("VGGT images: expected [B,S,3,H,W] or [S,3,H,W], got " +
                                SizesString(images));
  }
  if (!at::isFloatingType(images.scalar_type())) {
    return InvalidArgumentError(
        std::string("VGGT images: expected a floating dtype in [0,1], got ") +
        c10::toString(images.scalar_type()));
  }
  const int64_t n = images.dim();
  if (images.size(n - 3) != 3) {
    return InvalidArgumentError("VGGT images: expected 3 (RGB) channels, got shape " +
                                SizesString(images));
  }
  const int64_t height = images.size(n - 2);
  const int64_t width = images.size(n - 1);
  if (height < patch_size || width < patch_size || height % patch_size != 0 ||
      width % patch_size != 0) {
    return InvalidArgumentError(
        "VGGT images: H x W = " + std::to_string(height) + " x " + std::to_string(width) +
        " must be positive multiples of the patch size " + std::to_string(patch_size));
  }
  if (images.size(n - 4) < 1 || (n == 5 && images.size(0) < 1)) {
    return InvalidArgumentError("VGGT images: need at least one frame, got " + SizesString(images));
  }
  return OkStatus();
}

at::ScalarType ParameterDtype(const torch::nn::Module& module) {
  return module.parameters()[0].scalar_type();
}

std::vector<at::Tensor> LayersIn(const std::vector<at::Tensor>& layers, at::ScalarType dtype) {
  std::vector<at::Tensor> out = layers;
  for (at::Tensor& layer : out) {
    if (layer.defined() && layer.scalar_type() != dtype) layer = layer.to(dtype);
  }
  return out;
}

}  // namespace

const char* InferencePrecisionName(InferencePrecision precision) {
  switch (precision) {
    case InferencePrecision::kFloat32: return "f32";
    case InferencePrecision::kAutocastBf16: return "autocast";
    case InferencePrecision::kBf16: return "bf16";
    case InferencePrecision::kBf16Heads: return "bf16-heads";
  }
  return "?";
}

Result<InferencePrecision> ParseInferencePrecision(const std::string& name) {
  for (InferencePrecision p : {InferencePrecision::kFloat32, InferencePrecision::kAutocastBf16,
                               InferencePrecision::kBf16, InferencePrecision::kBf16Heads}) {
    if (name == InferencePrecisionName(p)) return p;
  }
  return InvalidArgumentError("inference precision '" + name +
                              "': expected f32, autocast, bf16 or bf16-heads");
}

Status Vggt::SetInferencePrecision(InferencePrecision precision, VggtForwardOptions* options) {
  const bool cuda = aggregator_->patch_embed().parameters()[0].is_cuda();
  if (precision != InferencePrecision::kFloat32 && !cuda) {
    return FailedPreconditionError(std::string("inference precision ") +
                                   InferencePrecisionName(precision) +
                                   ": bf16 inference needs the model on CUDA");
  }
  const bool bf16_aggregator =
      precision == InferencePrecision::kBf16 || precision == InferencePrecision::kBf16Heads;
  const bool bf16_heads = precision == InferencePrecision::kBf16Heads;
  const std::vector<std::pair<torch::nn::Module*, bool>> modules = {
      {aggregator_.get(), bf16_aggregator}, {camera_head_.get(), false},
      {depth_head_.get(), bf16_heads}, {point_head_.get(), bf16_heads}};
  // Check every module first, so that a refused change leaves the model as it was.
  for (const auto& [module, bf16] : modules) {
    for (const at::Tensor& p : module->parameters()) {
      const at::ScalarType want = bf16 ? at::kBFloat16 : at::kFloat;
      if (p.scalar_type() != want && p.scalar_type() != at::kFloat) {
        return FailedPreconditionError(
            std::string("inference precision ") + InferencePrecisionName(precision) + ": " +
            module->name() + " is " + c10::toString(p.scalar_type()) +
            " already (casts are one-way, from float32)");
      }
    }
  }
  if (bf16_aggregator && FoldLayerScaleEnabled()) FoldLayerScale();
  for (const auto& [module, bf16] : modules) {
    if (bf16) module->to(at::kBFloat16);
  }
  options->autocast_dtype.reset();
  if (precision == InferencePrecision::kAutocastBf16) options->autocast_dtype = at::kBFloat16;
  return OkStatus();
}

void Vggt::FoldLayerScale() {
  for (const auto* blocks : {&aggregator_->patch_embed().blocks(), &aggregator_->frame_blocks(),
                             &aggregator_->global_blocks()}) {
    for (const std::shared_ptr<Block>& block : *blocks) block->FoldLayerScale();
  }
}

Vggt::Vggt(const VggtConfig& config, const at::TensorOptions& options)
    : torch::nn::Module("VGGT"), config_(config) {
  const Status valid = config.Validate();
  COLON3R_CHECK(valid.ok()) << valid.message();
  aggregator_ = register_module("aggregator", std::make_shared<Aggregator>(config, options));
  camera_head_ = register_module("camera_head", std::make_shared<CameraHead>(config, options));
  point_head_ = register_module(
      "point_head", std::make_shared<DptHead>(config, 4, DptActivation::kInvLog, options));
  depth_head_ = register_module("depth_head",
                                std::make_shared<DptHead>(config, 2, DptActivation::kExp, options));
}

void Vggt::ResetParameters(uint64_t seed) {
  ResetAllParameters(*this, seed);
  // [choice] A from-scratch camera head starts at a 90-degree field of view (about that of
  // colonoscopes) instead of a random, possibly dead-ReLU one.
  camera_head_->SetInitialFieldOfView(kInitialFieldOfViewRadians);
}

at::ScalarType Vggt::dtype() const {
  return aggregator_->patch_embed().parameters()[0].scalar_type();
}

Result<VggtOutput> Vggt::Forward(const at::Tensor& images_in, const VggtForwardOptions& options) {
  RETURN_IF_ERROR(CheckImages(images_in, config_.patch_size));
  if (options.camera && options.camera_iterations < 1) {
    return InvalidArgumentError("VggtForwardOptions.camera_iterations: must be at least 1, got " +
                                std::to_string(options.camera_iterations));
  }
  try {
    const at::Tensor reference = aggregator_->patch_embed().parameters()[0];
    at::Tensor images = images_in.to(reference.device(), reference.scalar_type());
    if (images.dim() == 4) images = images.unsqueeze(0);
    const int64_t height = images.size(3);
    const int64_t width = images.size(4);

    std::vector<int64_t> keep = config_.dpt_layers;
    keep.push_back(config_.depth - 1);
    const bool autocast = options.autocast_dtype.has_value();
    if (autocast && !reference.is_cuda()) {
      return InvalidArgumentError(
          "VggtForwardOptions.autocast_dtype: mixed precision needs the model on CUDA");
    }
    AggregatorOutput aggregated;
    {
      // The official inference runs the aggregator under CUDA autocast (bf16 / fp16).
      std::optional<AutocastRegion> region;
      if (autocast) region.emplace(at::kCUDA, true, *options.autocast_dtype);
      aggregated = aggregator_->Forward(images, keep, options.activation_checkpointing);
    }
    // ... and the heads with autocast disabled, each in the dtype of its weights.
    std::optional<AutocastRegion> heads_region;
    if (autocast) heads_region.emplace(at::kCUDA, false, *options.autocast_dtype);

    VggtOutput out;
    const at::ScalarType camera_dtype = ParameterDtype(*camera_head_);
    out.aggregated_tokens_last = aggregated.layers.back().to(camera_dtype);
    // One conversion of the kept layers when both DPT heads share a dtype (the bf16 originals
    // are released), else one per head below. DPT heads under autocast take them in the weights'
    // dtype too: the layer norm first (float32 under autocast), its output cast for the
    // projections.
    const at::ScalarType depth_dtype = ParameterDtype(*depth_head_);
    const at::ScalarType point_dtype = ParameterDtype(*point_head_);
    if (point_dtype == depth_dtype) aggregated.layers = LayersIn(aggregated.layers, depth_dtype);
    // Autocast is per thread: entered inside each head's task (RunConcurrently).
    const auto dpt_region = [&](std::optional<AutocastRegion>* region) {
      if (autocast && options.autocast_dpt_heads) {
        region->emplace(at::kCUDA, true, *options.autocast_dtype);
      }
    };
    auto camera = [&] {
      out.pose_enc_list =
          camera_head_->Forward(out.aggregated_tokens_last, options.camera_iterations);
      out.pose_enc = out.pose_enc_list.back();
      auto [extrinsics, intrinsics] =
          geometry::PoseEncodingToExtriIntri(out.pose_enc, height, width);
      out.extrinsics = std::move(extrinsics);
      out.intrinsics = std::move(intrinsics);
    };
    auto depth = [&] {
      std::optional<AutocastRegion> region;
      dpt_region(&region);
      DptOutput d = depth_head_->Forward(LayersIn(aggregated.layers, depth_dtype), height, width,
                                         aggregated.patch_start_idx);
      out.depth = std::move(d.values);
      out.depth_conf = std::move(d.confidence);
    };
    auto points = [&] {
      std::optional<AutocastRegion> region;
      dpt_region(&region);
      DptOutput p = point_head_->Forward(LayersIn(aggregated.layers, point_dtype), height, width,
                                         aggregated.patch_start_idx);
      out.world_points = std::move(p.values);
      out.world_points_conf = std::move(p.confidence);
    };
    std::vector<std::function<void()>> heads;
    if (options.camera) heads.emplace_back(camera);
    if (options.depth) heads.emplace_back(depth);
    if (options.points) heads.emplace_back(points);
    const bool training = at::GradMode::is_enabled();
    if (reference.is_cuda() && ConcurrentHeadsEnabled() &&
        (!training || ConcurrentTrainingHeadsEnabled())) {
      // In training autograd runs each head's backward on its forward's stream, so the
      // backward's heads overlap too; the memory crossing streams is marked for the caching
      // allocator (the kept layers read by the side streams' heads, their outputs read by the
      // losses here), and the backward joins the side streams (model::Gradients).
      RunConcurrently(reference.device(), heads,
                      training ? aggregated.layers : std::vector<at::Tensor>{});
      if (training) {
        MarkUsedOnCurrentStream({out.depth, out.depth_conf, out.world_points,
                                 out.world_points_conf});
      }
    } else {
      for (const auto& head : heads) head();
    }
    return out;
  } catch (const c10::Error& e) {
    return InternalError(std::string("VGGT forward failed in LibTorch: ") +
                         e.what_without_backtrace());
  }
}

namespace {
// On by default since measured (PERF.md, 2026-12-24, H200, bf16-heads + graph): 1 frame 20.6 ->
// 18.8 ms, 8 frames 125.4 -> 123.1 ms, 32 frames even; its GPU tests (equal to the serial order,
// eager and graph-replayed; memory bounded) passed in the same call.
ProcessSwitch g_concurrent_heads{"COLON3R_CONCURRENT_HEADS", /*unset=*/true};

// On by default since measured (PERF.md, 2026-12-25, H100, small at 224 px, bf16, graphs, the
// teacher overlapped: 52.5 -> 44.3 ms per update); its GPU test passed in the same call.
ProcessSwitch g_concurrent_training_heads{"COLON3R_CONCURRENT_TRAINING_HEADS", /*unset=*/true};

// Off: measured faster (PERF.md, 2026-12-25, second session, H100: 8 frames -4.3 ms, 32 frames
// -12.0 ms) and within its GPU test's bound, but the 1B model's pose encoding moved further from
// float32 with it (mean absolute error 5.7e-3 -> 7.2e-3 at 8 frames; depth and points unchanged),
// unexplained: opt-in until that is understood.
ProcessSwitch g_fold_layer_scale{"COLON3R_FOLD_LAYER_SCALE", /*unset=*/false};
}  // namespace

void SetFoldLayerScale(bool enabled) { g_fold_layer_scale.Set(enabled); }

bool FoldLayerScaleEnabled() { return g_fold_layer_scale.Enabled(); }

void SetConcurrentHeads(bool enabled) { g_concurrent_heads.Set(enabled); }

bool ConcurrentHeadsEnabled() { return g_concurrent_heads.Enabled(); }

void SetConcurrentTrainingHeads(bool enabled) { g_concurrent_training_heads.Set(enabled); }

bool ConcurrentTrainingHeadsEnabled() { return g_concurrent_training_heads.Enabled(); }

Result<std::shared_ptr<Vggt>> CreateVggt(const VggtConfig& config, uint64_t seed) {
  RETURN_IF_ERROR(config.Validate());
  auto model = std::make_shared<Vggt>(config);
  model->ResetParameters(seed);
  return model;
}

}  // namespace colon3r::model
