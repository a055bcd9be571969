#include "colon3r/service/wire.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>

#include "colon3r/core/safetensors.hpp"
#include "colon3r/transport/names.hpp"

namespace colon3r::service {
namespace {

Status FieldError(const std::string& topic, const std::string& field, const std::string& what) {
  return InvalidArgumentError("topic " + topic + " field " + field + ": " + what);
}

}  // namespace

uint64_t DoubleBits(double v) {
  uint64_t b;
  std::memcpy(&b, &v, sizeof(b));
  return b;
}

double DoubleFromBits(uint64_t b) {
  double v;
  std::memcpy(&v, &b, sizeof(v));
  return v;
}

adaptation::TensorList ToCpu(const adaptation::TensorList& tensors) {
  adaptation::TensorList out;
  out.reserve(tensors.size());
  for (const auto& [k, t] : tensors) {
    out.emplace_back(k, t.defined() ? t.to(at::kCPU).contiguous() : t);
  }
  return out;
}

transport::WindowMsg ToWindowMsg(const std::string& run_id, int64_t update, int32_t slot,
                                 int64_t window_index, const data::WindowTensors& w, bool labels) {
  transport::WindowMsg m;
  m.run_id = run_id;
  m.update = update;
  m.slot = slot;
  m.window_index = window_index;
  m.sequence = w.sequence;
  m.start = w.start;
  m.tensors.emplace_back("images", w.images);
  if (w.intrinsics.defined()) m.tensors.emplace_back("intrinsics", w.intrinsics);
  if (labels) {
    m.tensors.emplace_back("depth", w.depth);
    m.tensors.emplace_back("valid", w.valid);
    m.tensors.emplace_back("extrinsics", w.extrinsics);
    m.tensors.emplace_back("world_points", w.world_points);
  }
  m.tensors = ToCpu(m.tensors);
  return m;
}

Result<data::WindowTensors> FromWindowMsg(const std::string& topic, const transport::WindowMsg& m,
                                          int64_t frames, int64_t width, bool labels) {
  data::WindowTensors w;
  w.sequence = m.sequence;
  w.start = m.start;
  const at::Tensor* images = transport::FindTensor(m.tensors, "images");
  if (images == nullptr) return FieldError(topic, "tensors[images]", "missing");
  if (images->scalar_type() != at::kFloat || images->dim() != 4 || images->size(0) != frames ||
      images->size(1) != 3 || images->size(3) != width) {
    return FieldError(topic, "tensors[images]",
                      "expected Float [" + std::to_string(frames) + ",3,H," +
                          std::to_string(width) + "], got " +
                          std::string(c10::toString(images->scalar_type())) + " " +
                          ShapeString(images->sizes().vec()));
  }
  w.images = *images;
  const int64_t s = frames, h = images->size(2);
  auto take = [&](const char* name, at::ScalarType dtype, std::vector<int64_t> shape,
                  bool required, at::Tensor* out) -> Status {
    const at::Tensor* t = transport::FindTensor(m.tensors, name);
    if (t == nullptr) {
      return required ? FieldError(topic, std::string("tensors[") + name + "]", "missing")
                      : OkStatus();
    }
    if (t->scalar_type() != dtype || t->sizes() != at::IntArrayRef(shape)) {
      return FieldError(topic, std::string("tensors[") + name + "]",
                        "expected " + std::string(c10::toString(dtype)) + " " + ShapeString(shape) +
                            ", got " + std::string(c10::toString(t->scalar_type())) + " " +
                            ShapeString(t->sizes().vec()));
    }
    *out = *t;
    return OkStatus();
  };
  RETURN_IF_ERROR(take("intrinsics", at::kFloat, {s, 3, 3}, false, &w.intrinsics));
  if (labels) {
    RETURN_IF_ERROR(take("depth", at::kFloat, {s, h, width}, true, &w.depth));
    RETURN_IF_ERROR(take("valid", at::kBool, {s, h, width}, true, &w.valid));
    RETURN_IF_ERROR(take("extrinsics", at::kFloat, {s, 3, 4}, true, &w.extrinsics));
    RETURN_IF_ERROR(take("world_points", at::kFloat, {s, h, width, 3}, true, &w.world_points));
  } else {
    for (const char* label : {"depth", "valid", "extrinsics", "world_points"}) {
      if (transport::FindTensor(m.tensors, label) != nullptr) {
        return FieldError(topic, std::string("tensors[") + label + "]",
                          "target windows carry no labels");
      }
    }
  }
  return w;
}

transport::PredictionMsg ToPredictionMsg(const std::string& run_id,
                                         const adaptation::TeacherPrediction& p) {
  transport::PredictionMsg m;
  m.run_id = run_id;
  m.update = p.update;
  m.window_index = p.window_index;
  m.teacher_version = p.teacher_version;
  m.weights_update = p.weights_update;
  m.tensors = ToCpu(p.ToTensors());
  return m;
}

Result<adaptation::TeacherPrediction> FromPredictionMsg(const std::string& topic,
                                                        const transport::PredictionMsg& m,
                                                        int64_t s, int64_t h, int64_t w) {
  auto p = adaptation::TeacherPrediction::FromTensors(m.tensors, s, h, w);
  if (!p.ok()) return p.status().WithContext("topic " + topic);
  p->update = m.update;
  p->window_index = m.window_index;
  p->teacher_version = m.teacher_version;
  p->weights_update = m.weights_update;
  return p;
}

transport::ReliabilityMsg ToReliabilityMsg(const std::string& run_id,
                                           const adaptation::ReliabilityMap& map) {
  transport::ReliabilityMsg m;
  m.run_id = run_id;
  m.update = map.update;
  m.window_index = map.window_index;
  m.teacher_version = map.teacher_version;
  m.teacher_valid = map.usable;
  m.reason = map.unusable_reason;
  m.tensors = ToCpu(map.ToTensors());
  m.attrs_json = nlohmann::json{{"frames", map.frames},
                                {"height", map.height},
                                {"width", map.width},
                                {"weights_update", map.weights_update},
                                {"teacher_valid", map.teacher_valid},
                                {"teacher_invalid_reason", map.teacher_invalid_reason},
                                {"window_median_depth_bits", DoubleBits(map.window_median_depth)}}
                     .dump();
  return m;
}

Result<adaptation::ReliabilityMap> FromReliabilityMsg(const std::string& topic,
                                                      const transport::ReliabilityMsg& m,
                                                      int64_t s, int64_t h, int64_t w) {
  ASSIGN_OR_RETURN(const JsonFields a,
                   JsonFields::Parse(m.attrs_json, "topic " + topic + " field attrs_json",
                                     StatusCode::kInvalidArgument));
  adaptation::ReliabilityMap map;
  map.update = m.update;
  map.window_index = m.window_index;
  map.teacher_version = m.teacher_version;
  map.usable = m.teacher_valid;
  map.unusable_reason = m.reason;
  ASSIGN_OR_RETURN(map.frames, a.Int("frames"));
  ASSIGN_OR_RETURN(map.height, a.Int("height"));
  ASSIGN_OR_RETURN(map.width, a.Int("width"));
  ASSIGN_OR_RETURN(map.weights_update, a.Int("weights_update"));
  ASSIGN_OR_RETURN(map.teacher_valid, a.Bool("teacher_valid"));
  ASSIGN_OR_RETURN(map.teacher_invalid_reason, a.String("teacher_invalid_reason"));
  ASSIGN_OR_RETURN(const uint64_t median_bits, a.Uint("window_median_depth_bits"));
  map.window_median_depth = DoubleFromBits(median_bits);
  if (map.frames != s || map.height != h || map.width != w) {
    return FieldError(topic, "attrs_json",
                      "window " + std::to_string(map.frames) + "x" + std::to_string(map.height) +
                          "x" + std::to_string(map.width) + ", expected " + std::to_string(s) +
                          "x" + std::to_string(h) + "x" + std::to_string(w));
  }
  const Status st = map.SetTensors(m.tensors);
  if (!st.ok()) return st.WithContext("topic " + topic);
  return map;
}

transport::GateStatsMsg ToGateStatsMsg(const std::string& run_id, const adaptation::GateStats& s) {
  transport::GateStatsMsg m;
  m.run_id = run_id;
  m.update = s.update;
  m.s_k = s.s_k;
  m.delta_scale = s.delta_scale;
  m.loss = s.loss;
  m.lambda_t = s.lambda_t;
  m.lr = s.lr;
  m.teacher_version_used = s.teacher_version_used;
  m.attrs_json = nlohmann::json{{"l_src", s.l_src},
                                {"l_cv", s.l_cv},
                                {"l_anc", s.l_anc},
                                {"w_seq", s.w_seq},
                                {"target_window", s.target_window},
                                {"weights_update_used", s.weights_update_used},
                                {"staleness", s.update - 1 - s.weights_update_used}}
                     .dump();
  return m;
}

transport::GateDecisionMsg ToGateDecisionMsg(const std::string& run_id,
                                             const training::GateDecision& d) {
  transport::GateDecisionMsg m;
  m.run_id = run_id;
  m.update = d.update;
  m.action = static_cast<int32_t>(d.action);
  m.q = d.q;
  m.s_k = d.s_k;
  m.delta_scale = d.delta_scale;
  m.teacher_version = d.teacher_version;
  m.accepted = d.accepted;
  m.rejected = d.rejected;
  m.sup_ok = d.sup_ok;
  m.scale_ok = d.scale_ok;
  return m;
}

Result<training::GateDecision> FromGateDecisionMsg(const std::string& topic,
                                                   const transport::GateDecisionMsg& m) {
  if (m.action < static_cast<int32_t>(training::GateAction::kHold) ||
      m.action > static_cast<int32_t>(training::GateAction::kReject)) {
    return FieldError(topic, "action", std::to_string(m.action) + " is not a gate action (0..3)");
  }
  training::GateDecision d;
  d.update = m.update;
  d.action = static_cast<training::GateAction>(m.action);
  d.q = m.q;
  d.s_k = m.s_k;
  d.delta_scale = m.delta_scale;
  d.teacher_version = m.teacher_version;
  d.accepted = m.accepted;
  d.rejected = m.rejected;
  d.sup_ok = m.sup_ok;
  d.scale_ok = m.scale_ok;
  return d;
}

nlohmann::json GateDecisionLine(const training::GateDecision& d) {
  return {{"update", d.update},
          {"action", training::GateActionName(d.action)},
          {"action_code", static_cast<int>(d.action)},
          {"q", d.q},
          {"s_k", std::isfinite(d.s_k) ? nlohmann::json(d.s_k) : nlohmann::json()},
          {"delta_scale",
           std::isfinite(d.delta_scale) ? nlohmann::json(d.delta_scale) : nlohmann::json()},
          {"s_k_bits", DoubleBits(d.s_k)},
          {"delta_scale_bits", DoubleBits(d.delta_scale)},
          {"teacher_version", d.teacher_version},
          {"accepted", d.accepted},
          {"rejected", d.rejected},
          {"sup_ok", d.sup_ok},
          {"scale_ok", d.scale_ok}};
}

Result<training::GateDecision> ParseGateDecisionLine(const JsonFields& f) {
  training::GateDecision d;
  ASSIGN_OR_RETURN(d.update, f.Int("update"));
  ASSIGN_OR_RETURN(const int64_t action, f.Int("action_code"));
  if (action < static_cast<int64_t>(training::GateAction::kHold) ||
      action > static_cast<int64_t>(training::GateAction::kReject)) {
    return DataLossError(f.where() + ": field 'action_code' = " + std::to_string(action) +
                         ": expected a gate action (0..3)");
  }
  d.action = static_cast<training::GateAction>(action);
  ASSIGN_OR_RETURN(d.q, f.Bool("q"));
  ASSIGN_OR_RETURN(const uint64_t s_k, f.Uint("s_k_bits"));
  ASSIGN_OR_RETURN(const uint64_t delta_scale, f.Uint("delta_scale_bits"));
  d.s_k = DoubleFromBits(s_k);
  d.delta_scale = DoubleFromBits(delta_scale);
  ASSIGN_OR_RETURN(d.teacher_version, f.Int("teacher_version"));
  ASSIGN_OR_RETURN(d.accepted, f.Int("accepted"));
  ASSIGN_OR_RETURN(d.rejected, f.Int("rejected"));
  ASSIGN_OR_RETURN(d.sup_ok, f.Bool("sup_ok"));
  ASSIGN_OR_RETURN(d.scale_ok, f.Bool("scale_ok"));
  return d;
}

Status ApplySnapshot(const transport::WeightsSnapshot& s, const model::NamedTensors& tensors) {
  if (s.tensors.size() != tensors.size()) {
    return InvalidArgumentError("topic " + std::string(transport::kTeacherWeightsManifestTopic) +
                                " field entries: " + std::to_string(s.tensors.size()) +
                                " tensors, the teacher has " + std::to_string(tensors.size()));
  }
  c10::NoGradGuard no_grad;
  for (const auto& [name, t] : tensors) {
    const at::Tensor* src = transport::FindTensor(s.tensors, name);
    if (src == nullptr || src->sizes() != t.sizes() || src->scalar_type() != t.scalar_type()) {
      return InvalidArgumentError("topic " + std::string(transport::kTeacherWeightsManifestTopic) +
                                  " field entries[" + name +
                                  "]: missing or of another shape / dtype");
    }
  }
  for (const auto& [name, t] : tensors) t.copy_(*transport::FindTensor(s.tensors, name));
  return OkStatus();
}

}  // namespace colon3r::service
