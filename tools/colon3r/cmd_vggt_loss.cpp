// `colon3r vggt-loss --pred OUT --gt GT [--json]`: VGGT's training objective (VGGT.md §11) of one
// prediction file (as `colon3r predict` writes it) against a ground-truth batch (extrinsics,
// intrinsics, depths, world_points, point_masks, images), with the official weights (camera 5,
// depth 1, point 1; gamma 0.6, alpha 0.2, valid range 0.98).
#include <ATen/ATen.h>

#include <cstdio>
#include <nlohmann/json.hpp>

#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/training/vggt_losses.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

// Adds a leading batch dimension of 1 when the tensor has `rank_without_batch` dims.
at::Tensor WithBatch(const at::Tensor& t, int64_t rank_without_batch) {
  return t.dim() == rank_without_batch ? t.unsqueeze(0) : t;
}

Status RunVggtLoss(const Flags& flags) {
  const std::string pred_path = flags.Get("pred");
  const std::string gt_path = flags.Get("gt");
  ASSIGN_OR_RETURN(SafetensorsFile pred, SafetensorsFile::Open(pred_path));
  ASSIGN_OR_RETURN(SafetensorsFile gt, SafetensorsFile::Open(gt_path));
  training::VggtPredictions p;
  for (int k = 0; pred.Contains("pose_enc_list." + std::to_string(k)); ++k) {
    ASSIGN_OR_RETURN(at::Tensor enc, ReadTensor(pred, "pose_enc_list." + std::to_string(k)));
    p.pose_enc_list.push_back(WithBatch(enc, 2));
  }
  if (p.pose_enc_list.empty()) {
    return NotFoundError(pred_path + ": no tensor 'pose_enc_list.0' (camera iterations)");
  }
  ASSIGN_OR_RETURN(at::Tensor depth, ReadTensor(pred, "depth"));
  ASSIGN_OR_RETURN(at::Tensor depth_conf, ReadTensor(pred, "depth_conf"));
  ASSIGN_OR_RETURN(at::Tensor points, ReadTensor(pred, "world_points"));
  ASSIGN_OR_RETURN(at::Tensor points_conf, ReadTensor(pred, "world_points_conf"));
  p.depth = WithBatch(depth, 4);
  p.depth_conf = WithBatch(depth_conf, 3);
  p.world_points = WithBatch(points, 4);
  p.world_points_conf = WithBatch(points_conf, 3);

  training::VggtBatch b;
  ASSIGN_OR_RETURN(at::Tensor extrinsics, ReadTensor(gt, "extrinsics"));
  ASSIGN_OR_RETURN(at::Tensor intrinsics, ReadTensor(gt, "intrinsics"));
  ASSIGN_OR_RETURN(at::Tensor depths, ReadTensor(gt, "depths"));
  ASSIGN_OR_RETURN(at::Tensor gt_points, ReadTensor(gt, "world_points"));
  ASSIGN_OR_RETURN(at::Tensor masks, ReadTensor(gt, "point_masks"));
  b.extrinsics = WithBatch(extrinsics, 3);
  b.intrinsics = WithBatch(intrinsics, 3);
  b.depths = WithBatch(depths, 3);
  b.world_points = WithBatch(gt_points, 4);
  b.point_masks = WithBatch(masks, 3);
  if (gt.Contains("images")) {
    ASSIGN_OR_RETURN(at::Tensor images, ReadTensor(gt, "images"));
    b.images = WithBatch(images, 4);
  }
  auto losses = training::ComputeVggtLosses(p, b, training::VggtLossOptions{});
  if (!losses.ok()) return losses.status().WithContext(pred_path + " vs " + gt_path);
  static const char* kKeys[] = {"loss_camera",     "loss_T",         "loss_R",
                                "loss_FL",         "loss_conf_depth", "loss_reg_depth",
                                "loss_grad_depth", "loss_conf_point", "loss_reg_point",
                                "loss_grad_point", "objective"};
  nlohmann::ordered_json json;
  for (const char* key : kKeys) {
    auto it = losses->find(key);
    if (it == losses->end()) return InternalError(std::string("loss '") + key + "' was not computed");
    json[key] = it->second.item<double>();
  }
  if (flags.GetSwitch("json")) {
    std::printf("%s\n", json.dump().c_str());
  } else {
    std::printf("| loss | value |\n|---|---|\n");
    for (const char* key : kKeys) std::printf("| %s | %.10g |\n", key, json[key].get<double>());
  }
  return OkStatus();
}

}  // namespace

Command VggtLossCommand() {
  return {"vggt-loss",
          "VGGT's training losses of a prediction file against a ground-truth batch",
          "colon3r vggt-loss --pred OUT.safetensors --gt GT.safetensors [--json]",
          {{"pred", "predictions as `colon3r predict` writes them", false, true, ""},
           {"gt", "extrinsics, intrinsics, depths, world_points, point_masks[, images]", false,
            true, ""},
           {"json", "print one JSON object with the official loss keys", true, false, ""}},
          &RunVggtLoss};
}

}  // namespace colon3r::cli
