#include "colon3r/model/vggt.hpp"

#include <optional>

#include "colon3r/tensor/torch_compat.hpp"

#include <c10/util/Exception.h>

#include <sstream>

#include "colon3r/core/check.hpp"
#include "colon3r/geometry/pose_encoding.hpp"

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

}  // namespace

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
      aggregated = aggregator_->Forward(images, keep);
    }
    // ... and the heads with autocast disabled, in the dtype of their weights.
    std::optional<AutocastRegion> heads_region;
    if (autocast) {
      heads_region.emplace(at::kCUDA, false, *options.autocast_dtype);
      for (at::Tensor& layer : aggregated.layers) {
        if (layer.defined()) layer = layer.to(reference.scalar_type());
      }
    }

    VggtOutput out;
    out.aggregated_tokens_last = aggregated.layers.back();
    if (options.camera) {
      out.pose_enc_list =
          camera_head_->Forward(out.aggregated_tokens_last, options.camera_iterations);
      out.pose_enc = out.pose_enc_list.back();
      auto [extrinsics, intrinsics] =
          geometry::PoseEncodingToExtriIntri(out.pose_enc, height, width);
      out.extrinsics = std::move(extrinsics);
      out.intrinsics = std::move(intrinsics);
    }
    if (options.depth) {
      DptOutput depth =
          depth_head_->Forward(aggregated.layers, height, width, aggregated.patch_start_idx);
      out.depth = std::move(depth.values);
      out.depth_conf = std::move(depth.confidence);
    }
    if (options.points) {
      DptOutput points =
          point_head_->Forward(aggregated.layers, height, width, aggregated.patch_start_idx);
      out.world_points = std::move(points.values);
      out.world_points_conf = std::move(points.confidence);
    }
    return out;
  } catch (const c10::Error& e) {
    return InternalError(std::string("VGGT forward failed in LibTorch: ") +
                         e.what_without_backtrace());
  }
}

Result<std::shared_ptr<Vggt>> CreateVggt(const VggtConfig& config, uint64_t seed) {
  RETURN_IF_ERROR(config.Validate());
  auto model = std::make_shared<Vggt>(config);
  model->ResetParameters(seed);
  return model;
}

}  // namespace colon3r::model
