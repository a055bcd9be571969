// Conversion between the C++ messages of messages.hpp and the idlc-generated C samples (private
// to colon3r::transport; the only file besides topic.cpp that sees colon3r_messages.h).
#pragma once

#include <ATen/ATen.h>
#include <dds/dds.h>

#include <memory>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/transport/messages.hpp"
#include "colon3r_messages.h"
#include "entity.hpp"

namespace colon3r::transport::internal {

// What a sample being written points into (tensor memory, shapes, nested structs): alive until
// dds_write returns. The vectors are sized before pointers into them are taken.
struct WriteScratch {
  std::vector<at::Tensor> tensors;  // CPU contiguous: the caller's tensors or copies of them
  std::vector<colon3r_msg_Tensor> wire_tensors;
  std::vector<colon3r_msg_ManifestEntry> entries;
};

// A sample lent by a reader (dds_take with a NULL buffer): returned (dds_return_loan) when the last
// reference dies, from any thread. Holding the reader's EntityRef keeps the reader, and through it
// the participant, alive until then: Cyclone frees a reader's loaned samples when it is deleted.
class Loan {
 public:
  Loan(std::shared_ptr<EntityRef> reader, void* sample)
      : reader_(std::move(reader)), sample_(sample) {}
  ~Loan();
  Loan(const Loan&) = delete;
  Loan& operator=(const Loan&) = delete;
  void* sample() const { return sample_; }

 private:
  std::shared_ptr<EntityRef> reader_;
  void* sample_;
};

// One specialization per message type: the C sample type, its topic descriptor and the two
// conversions. ToSample fills `out` with pointers into `msg` and `scratch` (no payload copy);
// FromSample makes tensors that are views of the loaned sample. Errors name `topic` and the field.
template <typename Msg>
struct Wire;

#define COLON3R_DECLARE_WIRE(MsgType, SampleType)                                               \
  template <>                                                                                   \
  struct Wire<MsgType> {                                                                        \
    using Sample = SampleType;                                                                  \
    static const dds_topic_descriptor_t* Descriptor() { return &SampleType##_desc; }            \
    static Status ToSample(const MsgType& msg, const std::string& topic, WriteScratch* scratch, \
                           Sample* out);                                                        \
    static Result<MsgType> FromSample(const Sample& in, const std::string& topic,               \
                                      const std::shared_ptr<Loan>& loan);                       \
  }

COLON3R_DECLARE_WIRE(WindowMsg, colon3r_msg_Window);
COLON3R_DECLARE_WIRE(PredictionMsg, colon3r_msg_Prediction);
COLON3R_DECLARE_WIRE(ReliabilityMsg, colon3r_msg_ReliabilityMap);
COLON3R_DECLARE_WIRE(GateStatsMsg, colon3r_msg_GateStats);
COLON3R_DECLARE_WIRE(GateDecisionMsg, colon3r_msg_GateDecision);
COLON3R_DECLARE_WIRE(HeartbeatMsg, colon3r_msg_Heartbeat);
COLON3R_DECLARE_WIRE(MapSummaryMsg, colon3r_msg_MapSummary);
COLON3R_DECLARE_WIRE(ControlMsg, colon3r_msg_Control);
COLON3R_DECLARE_WIRE(WeightsManifestMsg, colon3r_msg_WeightsManifest);
COLON3R_DECLARE_WIRE(WeightsChunkMsg, colon3r_msg_WeightsChunk);
COLON3R_DECLARE_WIRE(ChunkRequestMsg, colon3r_msg_ChunkRequest);

#undef COLON3R_DECLARE_WIRE

}  // namespace colon3r::transport::internal
