// The stage-2 records (colon3r/adaptation) as DDS messages (colon3r/transport) and back: one
// conversion per record, used by every service. Receiving conversions check the message against
// what the receiver expects and return InvalidArgument naming the topic and the field.
#pragma once

#include <cstdint>
#include <string>

#include "colon3r/adaptation/records.hpp"
#include "colon3r/core/json_fields.hpp"
#include "colon3r/core/status.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/training/gate.hpp"
#include "colon3r/transport/messages.hpp"

namespace colon3r::service {

// A window as SourceWindow / TargetWindow: images [S,3,H,W] F32, intrinsics [S,3,3] when known,
// and (labels = true) depth, valid, extrinsics, world_points. The tensors are shared, not copied.
transport::WindowMsg ToWindowMsg(const std::string& run_id, int64_t update, int32_t slot,
                                 int64_t window_index, const data::WindowTensors& window,
                                 bool labels);
// The window of a message, with the shapes checked: S frames (`frames`), W = `width`, and labels
// required or forbidden. InvalidArgument "topic T field tensors[images]: ...".
Result<data::WindowTensors> FromWindowMsg(const std::string& topic, const transport::WindowMsg& msg,
                                          int64_t frames, int64_t width, bool labels);

transport::PredictionMsg ToPredictionMsg(const std::string& run_id,
                                         const adaptation::TeacherPrediction& prediction);
Result<adaptation::TeacherPrediction> FromPredictionMsg(const std::string& topic,
                                                        const transport::PredictionMsg& msg,
                                                        int64_t frames, int64_t height,
                                                        int64_t width);

transport::ReliabilityMsg ToReliabilityMsg(const std::string& run_id,
                                           const adaptation::ReliabilityMap& map);
Result<adaptation::ReliabilityMap> FromReliabilityMsg(const std::string& topic,
                                                      const transport::ReliabilityMsg& msg,
                                                      int64_t frames, int64_t height,
                                                      int64_t width);

transport::GateStatsMsg ToGateStatsMsg(const std::string& run_id, const adaptation::GateStats& s);
transport::GateDecisionMsg ToGateDecisionMsg(const std::string& run_id,
                                             const training::GateDecision& d);
// InvalidArgument naming the field for an action code that is not a GateAction.
Result<training::GateDecision> FromGateDecisionMsg(const std::string& topic,
                                                   const transport::GateDecisionMsg& msg);

// A decision as one line of the gate's log (logs/<mode>.gate.jsonl; doubles also as their bits, so
// a restarted gate answers a repeated request bit for bit) and back. The reader names the line
// (`line.where()`) and the field for a field that is missing or of another type and for an action
// code that is not a GateAction.
nlohmann::json GateDecisionLine(const training::GateDecision& d);
Result<training::GateDecision> ParseGateDecisionLine(const JsonFields& line);

// A double as its bit pattern and back: JSON attributes and logs carry doubles this way so that NaN
// and every last bit survive.
uint64_t DoubleBits(double v);
double DoubleFromBits(uint64_t bits);

// Copies a TeacherWeights snapshot into a teacher's trainable tensors (teacher, mapper);
// InvalidArgument naming the tensor when the snapshot does not hold exactly those tensors.
Status ApplySnapshot(const transport::WeightsSnapshot& snapshot, const model::NamedTensors& tensors);

// Tensors moved to the CPU (the wire carries host memory); `device` tensors unchanged on CPU.
adaptation::TensorList ToCpu(const adaptation::TensorList& tensors);

}  // namespace colon3r::service
