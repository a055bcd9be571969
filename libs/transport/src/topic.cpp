#include "colon3r/transport/topic.hpp"

#include <atomic>
#include <cstring>

#include "colon3r/core/logging.hpp"
#include "entity.hpp"
#include "qos_internal.hpp"
#include "wire.hpp"

namespace colon3r::transport {
namespace internal {

struct WriterState {
  std::string topic;
  QosClass qos;
  std::shared_ptr<EntityRef> participant;
  std::shared_ptr<EntityRef> writer;  // parent: the topic entity
};

struct ReaderState {
  std::string topic;
  QosClass qos;
  std::string expected_run_id;
  std::shared_ptr<EntityRef> reader;  // parent: the topic entity
  std::atomic<int64_t> rejected{0};
};

namespace {

// Take() returns at most this many samples per call, so that a fast writer cannot keep one call
// going forever.
constexpr int kMaxTakePerCall = 256;

std::string TopicWhat(const std::string& topic) { return "topic " + topic; }

template <typename Msg>
Result<std::shared_ptr<EntityRef>> CreateTopic(const Participant& participant,
                                               const std::string& topic) {
  RETURN_IF_ERROR(RequireEntity(participant.internal_entity(), TopicWhat(topic) + ": participant"));
  const dds_entity_t handle =
      dds_create_topic(participant.internal_entity()->handle(), Wire<Msg>::Descriptor(),
                       topic.c_str(), nullptr, nullptr);
  if (handle < 0) {
    return DdsError(
        TopicWhat(topic) + ": dds_create_topic(type " + Wire<Msg>::Descriptor()->m_typename + ")",
        handle);
  }
  return std::make_shared<EntityRef>(handle, TopicWhat(topic), participant.internal_entity());
}

// Logs a dropped sample: every one of the first 10, then every 100th (a misconfigured peer must
// not flood the log).
void LogRejected(int64_t count, const std::string& message) {
  if (count <= 10 || count % 100 == 0) {
    GetLogger("transport")->warn("{} (dropped so far on this reader: {})", message, count);
  }
}

// Installed when a Reader object is destroyed while tensors of its samples (or a waitset's read
// condition) still keep the DDS reader alive: nobody takes from it any more, so take and drop what
// arrives, lest a work reader fill its history and stall delivery to the whole process.
extern "C" void DrainOnDataAvailable(dds_entity_t reader, void* /*arg*/) {
  while (true) {
    void* buffer[1] = {nullptr};
    dds_sample_info_t info;
    const dds_return_t n = dds_take(reader, buffer, &info, 1, 1);
    if (n <= 0) return;
    (void)dds_return_loan(reader, buffer, n);
  }
}

void DrainAfterClose(const std::shared_ptr<EntityRef>& reader) {
  if (reader == nullptr || reader.use_count() <= 1) return;  // deleted right after this
  dds_listener_t* listener = dds_create_listener(nullptr);
  dds_lset_data_available(listener, DrainOnDataAvailable);
  const dds_return_t rc = dds_set_listener(reader->handle(), listener);
  dds_delete_listener(listener);
  if (rc < 0) {
    GetLogger("transport")
        ->warn("dds_set_listener({}): {} (rc {})", reader->what(), dds_strretcode(rc), rc);
  }
  DrainOnDataAvailable(reader->handle(), nullptr);  // what is there already
}

}  // namespace
}  // namespace internal

using internal::DdsError;
using internal::EntityRef;
using internal::Wire;

// ----------------------------------------------------------------------------------------------
// Writer

template <typename Msg>
Writer<Msg>::Writer(std::unique_ptr<internal::WriterState> state) : state_(std::move(state)) {}
template <typename Msg>
Writer<Msg>::Writer(Writer&&) noexcept = default;
template <typename Msg>
Writer<Msg>& Writer<Msg>::operator=(Writer&&) noexcept = default;
template <typename Msg>
Writer<Msg>::~Writer() = default;

template <typename Msg>
Result<Writer<Msg>> Writer<Msg>::Create(Participant& participant, const std::string& topic,
                                        QosClass qos) {
  ASSIGN_OR_RETURN(std::shared_ptr<EntityRef> topic_entity,
                   internal::CreateTopic<Msg>(participant, topic));
  internal::QosPtr dds_qos = internal::MakeQos(qos, internal::Endpoint::kWriter);
  const dds_entity_t writer = dds_create_writer(participant.internal_entity()->handle(),
                                                topic_entity->handle(), dds_qos.get(), nullptr);
  if (writer < 0) {
    return DdsError("topic " + topic + ": dds_create_writer(qos " + QosClassName(qos) + ")",
                    writer);
  }
  auto state = std::make_unique<internal::WriterState>();
  state->topic = topic;
  state->qos = qos;
  state->participant = participant.internal_entity();
  state->writer = std::make_shared<EntityRef>(writer, "writer of " + topic, topic_entity);
  return Writer(std::move(state));
}

template <typename Msg>
Status Writer<Msg>::Write(const Msg& msg) {
  if (state_ == nullptr) return FailedPreconditionError("Writer used after being moved from");
  internal::WriteScratch scratch;
  typename Wire<Msg>::Sample sample;
  std::memset(&sample, 0, sizeof(sample));
  RETURN_IF_ERROR(Wire<Msg>::ToSample(msg, state_->topic, &scratch, &sample));
  const dds_return_t rc = dds_write(state_->writer->handle(), &sample);
  if (rc < 0) return DdsError("topic " + state_->topic + ": dds_write", rc);
  return OkStatus();
}

template <typename Msg>
Result<int> Writer<Msg>::MatchedReaders() const {
  if (state_ == nullptr) return FailedPreconditionError("Writer used after being moved from");
  dds_publication_matched_status_t status;
  const dds_return_t rc = dds_get_publication_matched_status(state_->writer->handle(), &status);
  if (rc < 0)
    return DdsError("topic " + state_->topic + ": dds_get_publication_matched_status", rc);
  return static_cast<int>(status.current_count);
}

template <typename Msg>
Status Writer<Msg>::WaitForReaders(int n, std::chrono::milliseconds timeout) {
  if (state_ == nullptr) return FailedPreconditionError("Writer used after being moved from");
  const std::string what = "topic " + state_->topic;
  const dds_entity_t writer = state_->writer->handle();
  dds_return_t rc = dds_set_status_mask(writer, DDS_PUBLICATION_MATCHED_STATUS);
  if (rc < 0) return DdsError(what + ": dds_set_status_mask", rc);
  const dds_entity_t waitset = dds_create_waitset(state_->participant->handle());
  if (waitset < 0) return DdsError(what + ": dds_create_waitset", waitset);
  EntityRef waitset_ref(waitset, "waitset of " + what, nullptr);
  rc = dds_waitset_attach(waitset, writer, 0);
  if (rc < 0) return DdsError(what + ": dds_waitset_attach(writer)", rc);
  const dds_time_t deadline = dds_time() + internal::ToDdsDuration(timeout);
  int matched = 0;
  while (true) {
    // Reading the status resets its trigger, so a match after this call wakes the wait below.
    ASSIGN_OR_RETURN(matched, MatchedReaders());
    if (matched >= n) return OkStatus();
    rc = dds_waitset_wait_until(waitset, nullptr, 0, deadline);
    if (rc < 0) return DdsError(what + ": dds_waitset_wait_until", rc);
    if (rc == 0) break;  // deadline passed
  }
  ASSIGN_OR_RETURN(matched, MatchedReaders());
  if (matched >= n) return OkStatus();
  return UnavailableError(what + ": " + std::to_string(matched) + " reader(s) matched after " +
                          std::to_string(timeout.count()) + " ms, expected at least " +
                          std::to_string(n));
}

template <typename Msg>
const std::string& Writer<Msg>::topic() const {
  static const std::string kMovedFrom = "(moved from)";
  return state_ != nullptr ? state_->topic : kMovedFrom;
}

// ----------------------------------------------------------------------------------------------
// Reader

template <typename Msg>
Reader<Msg>::Reader(std::unique_ptr<internal::ReaderState> state) : state_(std::move(state)) {}
template <typename Msg>
Reader<Msg>::Reader(Reader&&) noexcept = default;
template <typename Msg>
Reader<Msg>& Reader<Msg>::operator=(Reader&& other) noexcept {
  if (this != &other) {
    if (state_ != nullptr) internal::DrainAfterClose(state_->reader);
    state_ = std::move(other.state_);
  }
  return *this;
}
template <typename Msg>
Reader<Msg>::~Reader() {
  if (state_ != nullptr) internal::DrainAfterClose(state_->reader);
}

template <typename Msg>
Result<Reader<Msg>> Reader<Msg>::Create(Participant& participant, const std::string& topic,
                                        QosClass qos, std::string expected_run_id) {
  ASSIGN_OR_RETURN(std::shared_ptr<EntityRef> topic_entity,
                   internal::CreateTopic<Msg>(participant, topic));
  internal::QosPtr dds_qos = internal::MakeQos(qos, internal::Endpoint::kReader);
  const dds_entity_t reader = dds_create_reader(participant.internal_entity()->handle(),
                                                topic_entity->handle(), dds_qos.get(), nullptr);
  if (reader < 0) {
    return DdsError("topic " + topic + ": dds_create_reader(qos " + QosClassName(qos) + ")",
                    reader);
  }
  auto state = std::make_unique<internal::ReaderState>();
  state->topic = topic;
  state->qos = qos;
  state->expected_run_id = std::move(expected_run_id);
  state->reader = std::make_shared<EntityRef>(reader, "reader of " + topic, topic_entity);
  return Reader(std::move(state));
}

template <typename Msg>
Result<std::vector<Msg>> Reader<Msg>::Take() {
  if (state_ == nullptr) return FailedPreconditionError("Reader used after being moved from");
  using Sample = typename Wire<Msg>::Sample;
  std::vector<Msg> out;
  for (int i = 0; i < internal::kMaxTakePerCall; ++i) {
    // One sample per loan, so that each message pins only its own memory.
    void* buffer[1] = {nullptr};
    dds_sample_info_t info;
    const dds_return_t n = dds_take(state_->reader->handle(), buffer, &info, 1, 1);
    if (n < 0) return DdsError("topic " + state_->topic + ": dds_take", n);
    if (n == 0) break;
    auto loan = std::make_shared<internal::Loan>(state_->reader, buffer[0]);
    if (!info.valid_data) continue;  // instance-state notice (disposed / no writers)
    const Sample& sample = *static_cast<const Sample*>(buffer[0]);
    if (!state_->expected_run_id.empty()) {
      const char* run_id = sample.run_id != nullptr ? sample.run_id : "";
      if (state_->expected_run_id != run_id) {
        const int64_t count = ++state_->rejected;
        internal::LogRejected(count, "topic " + state_->topic +
                                         " field run_id: dropped a sample of run '" + run_id +
                                         "', expected '" + state_->expected_run_id + "'");
        continue;
      }
    }
    Result<Msg> msg = Wire<Msg>::FromSample(sample, state_->topic, loan);
    if (!msg.ok()) {
      const int64_t count = ++state_->rejected;
      internal::LogRejected(count, "dropped a malformed sample: " + msg.status().message());
      continue;
    }
    out.push_back(std::move(msg).value());
  }
  return out;
}

template <typename Msg>
int64_t Reader<Msg>::rejected() const {
  return state_ != nullptr ? state_->rejected.load() : 0;
}

template <typename Msg>
Result<int> Reader<Msg>::MatchedWriters() const {
  if (state_ == nullptr) return FailedPreconditionError("Reader used after being moved from");
  dds_subscription_matched_status_t status;
  const dds_return_t rc = dds_get_subscription_matched_status(state_->reader->handle(), &status);
  if (rc < 0) {
    return DdsError("topic " + state_->topic + ": dds_get_subscription_matched_status", rc);
  }
  return static_cast<int>(status.current_count);
}

template <typename Msg>
Result<int> Reader<Msg>::AliveWriters() const {
  if (state_ == nullptr) return FailedPreconditionError("Reader used after being moved from");
  dds_liveliness_changed_status_t status;
  const dds_return_t rc = dds_get_liveliness_changed_status(state_->reader->handle(), &status);
  if (rc < 0) {
    return DdsError("topic " + state_->topic + ": dds_get_liveliness_changed_status", rc);
  }
  return static_cast<int>(status.alive_count);
}

template <typename Msg>
const std::string& Reader<Msg>::topic() const {
  static const std::string kMovedFrom = "(moved from)";
  return state_ != nullptr ? state_->topic : kMovedFrom;
}

template <typename Msg>
const std::shared_ptr<internal::EntityRef>& Reader<Msg>::internal_entity() const {
  static const std::shared_ptr<internal::EntityRef> kNone;
  return state_ != nullptr ? state_->reader : kNone;
}

#define COLON3R_INSTANTIATE(MsgType) \
  template class Writer<MsgType>;    \
  template class Reader<MsgType>

COLON3R_INSTANTIATE(WindowMsg);
COLON3R_INSTANTIATE(PredictionMsg);
COLON3R_INSTANTIATE(ReliabilityMsg);
COLON3R_INSTANTIATE(GateStatsMsg);
COLON3R_INSTANTIATE(GateDecisionMsg);
COLON3R_INSTANTIATE(HeartbeatMsg);
COLON3R_INSTANTIATE(MapSummaryMsg);
COLON3R_INSTANTIATE(ControlMsg);
COLON3R_INSTANTIATE(WeightsManifestMsg);
COLON3R_INSTANTIATE(WeightsChunkMsg);
COLON3R_INSTANTIATE(ChunkRequestMsg);

#undef COLON3R_INSTANTIATE

}  // namespace colon3r::transport
