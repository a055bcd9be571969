#include "colon3r/adaptation/teacher.hpp"

#include <c10/core/GradMode.h>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/tensor/upload.hpp"
#include "colon3r/training/ema.hpp"

namespace colon3r::adaptation {

Result<TeacherPrediction> PredictTeacher(model::Vggt& teacher, const data::WindowTensors& window,
                                         const at::Device& device, int64_t update,
                                         int64_t window_index, int64_t teacher_version,
                                         int64_t weights_update,
                                         const model::VggtForwardOptions& forward) {
  return PredictTeacher(
      [&](const at::Tensor& images) { return teacher.Forward(images, forward); }, window, device,
      update, window_index, teacher_version, weights_update);
}

Result<TeacherPrediction> PredictTeacher(const ModelForward& forward,
                                         const data::WindowTensors& window,
                                         const at::Device& device, int64_t update,
                                         int64_t window_index, int64_t teacher_version,
                                         int64_t weights_update) {
  c10::NoGradGuard no_grad;
  ASSIGN_OR_RETURN(Prediction tp, Predict(forward, window, device));
  TeacherPrediction p;
  p.update = update;
  p.window_index = window_index;
  p.teacher_version = teacher_version;
  p.weights_update = weights_update;
  // Copies: a graph's outputs are overwritten by its next replay (four small tensors).
  p.depth = tp.depth.clone(at::MemoryFormat::Contiguous);
  p.depth_conf = tp.out.depth_conf.squeeze(0).clone(at::MemoryFormat::Contiguous);
  p.extrinsics = tp.out.extrinsics.squeeze(0).clone(at::MemoryFormat::Contiguous);
  p.intrinsics = tp.out.intrinsics.squeeze(0).clone(at::MemoryFormat::Contiguous);
  return p;
}

Result<ReliabilityMap> ScoreTeacher(const data::WindowTensors& window,
                                    const TeacherPrediction& prediction, TargetCamera camera,
                                    const reliability::ReliabilityOptions& options,
                                    const at::Device& device) {
  c10::NoGradGuard no_grad;
  reliability::WindowGeometry geometry;
  geometry.depth = UploadAsync(prediction.depth, device);
  geometry.depth_conf = UploadAsync(prediction.depth_conf, device);
  geometry.extrinsics = UploadAsync(prediction.extrinsics, device);
  geometry.intrinsics = camera == TargetCamera::kCalibrated
                            ? UploadAsync(window.intrinsics, device)
                            : UploadAsync(prediction.intrinsics, device);
  // C_geo's first clause (METHOD.md §5): a teacher with non-finite or non-positive outputs
  // (e.g. a collapsed field of view early in training) supervises nothing: w = 0. One read.
  const at::Tensor& k = geometry.intrinsics;
  const bool finite =
      at::stack({at::isfinite(geometry.depth).all(), (geometry.depth > 0).all(),
                 at::isfinite(geometry.extrinsics).all(), at::isfinite(k).all(),
                 (k.select(-1, 0).select(-1, 0) > 0).all(),
                 (k.select(-1, 1).select(-1, 1) > 0).all()})
          .all()
          .item<bool>();
  ReliabilityMap map;
  if (finite) {
    ASSIGN_OR_RETURN(const reliability::TeacherReliability tr,
                     reliability::ComputeTeacherReliability(UploadAsync(window.images, device),
                                                            geometry, options));
    map = ReliabilityMap::FromTeacher(tr);
  } else {
    map.frames = geometry.depth.size(0);
    map.height = geometry.depth.size(1);
    map.width = geometry.depth.size(2);
    map.usable = false;
    map.unusable_reason = "teacher output not finite or not positive";
  }
  map.update = prediction.update;
  map.window_index = prediction.window_index;
  map.teacher_version = prediction.teacher_version;
  map.weights_update = prediction.weights_update;
  return map;
}

Status TeacherState::Apply(const training::GateDecision& d, const model::NamedTensors& student) {
  if (d.update != last_update_ + 1) {
    return FailedPreconditionError("teacher decision for update " + std::to_string(d.update) +
                                   ", expected update " + std::to_string(last_update_ + 1));
  }
  const bool moves =
      d.action == training::GateAction::kSync || d.action == training::GateAction::kAccept;
  if (d.teacher_version != version_ + (moves ? 1 : 0)) {
    return FailedPreconditionError("teacher decision for update " + std::to_string(d.update) +
                                   " has teacher_version " + std::to_string(d.teacher_version) +
                                   ", expected " + std::to_string(version_ + (moves ? 1 : 0)));
  }
  if (d.action == training::GateAction::kSync) {
    RETURN_IF_ERROR(training::CopyInto(tensors_, student));
  } else if (d.action == training::GateAction::kAccept) {
    RETURN_IF_ERROR(training::EmaUpdate(tensors_, student, ema_momentum_));
  }
  last_update_ = d.update;
  version_ = d.teacher_version;
  if (moves) weights_update_ = d.update;
  return OkStatus();
}

void TeacherState::Restore(int64_t last_update, int64_t version, int64_t weights_update) {
  last_update_ = last_update;
  version_ = version;
  weights_update_ = weights_update;
}

model::NamedTensors CloneTensors(const model::NamedTensors& tensors) {
  model::NamedTensors out;
  out.reserve(tensors.size());
  for (const auto& [k, t] : tensors) out.emplace_back(k, t.detach().clone());
  return out;
}

Result<Teacher> LoadTeacherWithState(const AdaptationRun& run) {
  Teacher teacher;
  if (!run.traits.target) return teacher;
  ASSIGN_OR_RETURN(teacher.model, LoadTeacher(run));
  teacher.state = TeacherState(model::NamedTrainableParameters(*teacher.model), run.gate.ema_momentum);
  return teacher;
}

}  // namespace colon3r::adaptation
