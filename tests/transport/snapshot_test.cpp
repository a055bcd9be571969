#include "colon3r/transport/snapshot.hpp"

#include <algorithm>
#include <random>

#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/transport/waitset.hpp"
#include "transport_testing.hpp"

namespace colon3r::transport {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::TestOptions;
using testing::UniqueDomainId;

// A small snapshot of every dtype, a scalar and an empty tensor: ~3.4 KB.
WeightsSnapshot MakeSnapshot(int64_t version, int64_t as_of_update, uint64_t seed = 5) {
  ManualSeedCpu(seed);
  WeightsSnapshot snapshot;
  snapshot.run_id = "run-a";
  snapshot.version = version;
  snapshot.as_of_update = as_of_update;
  snapshot.tensors = {
      {"blocks.0.lora_a", at::randn({16, 40}, at::kFloat)},
      {"blocks.0.lora_b", at::randn({40, 3}, at::kDouble)},
      {"blocks.0.scale", at::scalar_tensor(0.5, at::kFloat)},
      {"head.bf16", at::randn({33}, at::kBFloat16)},
      {"head.half", at::randn({5, 3}, at::kHalf)},
      {"step", at::arange(0, 9, at::kLong)},
      {"mask", at::randn({17}).gt(0)},
      {"empty", at::empty({0, 4}, at::kFloat)},
  };
  return snapshot;
}

void ExpectSameSnapshot(const WeightsSnapshot& got, const WeightsSnapshot& sent) {
  EXPECT_EQ(got.run_id, sent.run_id);
  EXPECT_EQ(got.version, sent.version);
  EXPECT_EQ(got.as_of_update, sent.as_of_update);
  ASSERT_EQ(got.tensors.size(), sent.tensors.size());
  for (size_t i = 0; i < sent.tensors.size(); ++i) {
    const auto& [name, expected] = sent.tensors[i];
    EXPECT_EQ(got.tensors[i].first, name);
    EXPECT_EQ(got.tensors[i].second.scalar_type(), expected.scalar_type()) << name;
    EXPECT_EQ(got.tensors[i].second.sizes(), expected.sizes()) << name;
    EXPECT_TRUE(at::equal(got.tensors[i].second, expected)) << name;
  }
}

// ---- SnapshotAssembler (no DDS) ----

TEST(SnapshotAssembler, AssemblesChunksArrivingInAnyOrderAroundTheManifest) {
  const WeightsSnapshot sent = MakeSnapshot(5, 12);
  ASSERT_OK_AND_ASSIGN(PackedSnapshot packed, PackSnapshot(sent, 256));
  ASSERT_GT(packed.chunks.size(), 8u);
  std::vector<WeightsChunkMsg> chunks = packed.chunks;
  std::shuffle(chunks.begin(), chunks.end(), std::mt19937(7));

  SnapshotAssembler assembler;
  // Half the chunks before the manifest (the publisher writes it last), half after.
  const size_t half = chunks.size() / 2;
  for (size_t i = 0; i < half; ++i) ASSERT_OK(assembler.AddChunk(chunks[i]));
  EXPECT_FALSE(assembler.assembling().has_value());
  ASSERT_OK(assembler.AddManifest(packed.manifest));
  EXPECT_EQ(assembler.MissingChunks().size(), chunks.size() - half);
  for (size_t i = half; i < chunks.size(); ++i) {
    EXPECT_FALSE(assembler.complete());
    ASSERT_OK(assembler.AddChunk(chunks[i]));
  }
  ASSERT_OK(assembler.AddChunk(chunks[0]));  // a duplicate is harmless
  ASSERT_TRUE(assembler.complete());
  ASSERT_OK_AND_ASSIGN(WeightsSnapshot got, assembler.TakeSnapshot());
  ExpectSameSnapshot(got, sent);
  EXPECT_EQ(assembler.last_applied(), (SnapshotId{5, 12}));
  EXPECT_FALSE(assembler.assembling().has_value());
  EXPECT_THAT(assembler.TakeSnapshot().status(),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("no snapshot")));
}

TEST(SnapshotAssembler, NeverAppliesAChunkWhoseChecksumMismatches) {
  const WeightsSnapshot sent = MakeSnapshot(5, 12);
  ASSERT_OK_AND_ASSIGN(PackedSnapshot packed, PackSnapshot(sent, 1024));
  SnapshotAssembler assembler;
  ASSERT_OK(assembler.AddManifest(packed.manifest));
  for (size_t i = 0; i < packed.chunks.size(); ++i) {
    if (i != 1) {
      ASSERT_OK(assembler.AddChunk(packed.chunks[i]));
    }
  }
  // Data corrupted in transit: the chunk's own checksum no longer matches.
  WeightsChunkMsg corrupt = packed.chunks[1];
  corrupt.data = corrupt.data.clone();
  corrupt.data.data_ptr<uint8_t>()[10] ^= 0x01;
  EXPECT_THAT(assembler.AddChunk(corrupt),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("topic colon3r/TeacherWeightsChunk field checksum"),
                             HasSubstr("chunk 1 of snapshot version 5 (update 12)"))));
  // Consistent with itself but not with the manifest.
  corrupt.checksum = ChunkChecksum(corrupt.data.data_ptr(), corrupt.data.numel());
  EXPECT_THAT(assembler.AddChunk(corrupt),
              StatusIs(StatusCode::kDataLoss, HasSubstr("(manifest)")));
  // A chunk of the wrong length.
  WeightsChunkMsg short_chunk = packed.chunks[1];
  short_chunk.data = short_chunk.data.narrow(0, 0, 100).clone();
  short_chunk.checksum = ChunkChecksum(short_chunk.data.data_ptr(), 100);
  EXPECT_THAT(assembler.AddChunk(short_chunk),
              StatusIs(StatusCode::kDataLoss, HasSubstr("field data: chunk 1")));
  EXPECT_FALSE(assembler.complete());
  EXPECT_THAT(assembler.MissingChunks(), ElementsAre(1u));

  ASSERT_OK(assembler.AddChunk(packed.chunks[1]));  // the re-sent, correct chunk
  ASSERT_OK_AND_ASSIGN(WeightsSnapshot got, assembler.TakeSnapshot());
  ExpectSameSnapshot(got, sent);
}

TEST(SnapshotAssembler, RejectsManifestsOlderThanTheLastAppliedAsStale) {
  ASSERT_OK_AND_ASSIGN(PackedSnapshot v5, PackSnapshot(MakeSnapshot(5, 12), 1024));
  SnapshotAssembler assembler;
  ASSERT_OK(assembler.AddManifest(v5.manifest));
  for (const auto& chunk : v5.chunks) ASSERT_OK(assembler.AddChunk(chunk));
  ASSERT_OK(assembler.TakeSnapshot().status());

  ASSERT_OK_AND_ASSIGN(PackedSnapshot v3, PackSnapshot(MakeSnapshot(3, 20), 1024));
  EXPECT_THAT(assembler.AddManifest(v3.manifest),
              StatusIs(StatusCode::kFailedPrecondition,
                       HasSubstr("topic colon3r/TeacherWeightsManifest field version: stale "
                                 "version 3, expected >= 5")));
  ASSERT_OK_AND_ASSIGN(PackedSnapshot v5_older, PackSnapshot(MakeSnapshot(5, 11), 1024));
  EXPECT_THAT(assembler.AddManifest(v5_older.manifest),
              StatusIs(StatusCode::kFailedPrecondition,
                       HasSubstr("field as_of_update: stale version 11, expected >= 12")));
  // The applied snapshot again (transient-local redelivery) is ignored, not an error.
  ASSERT_OK(assembler.AddManifest(v5.manifest));
  EXPECT_FALSE(assembler.assembling().has_value());
  // Chunks of old snapshots are ignored too.
  ASSERT_OK(assembler.AddChunk(v3.chunks[0]));
  EXPECT_FALSE(assembler.assembling().has_value());
  // A newer one is taken.
  ASSERT_OK_AND_ASSIGN(PackedSnapshot v6, PackSnapshot(MakeSnapshot(6, 13), 1024));
  ASSERT_OK(assembler.AddManifest(v6.manifest));
  EXPECT_EQ(assembler.assembling(), (SnapshotId{6, 13}));
}

TEST(SnapshotAssembler, RejectsInconsistentManifestsAndChunkIndicesOutOfRange) {
  ASSERT_OK_AND_ASSIGN(PackedSnapshot packed, PackSnapshot(MakeSnapshot(2, 2), 1024));
  SnapshotAssembler assembler;
  WeightsManifestMsg bad = packed.manifest;
  bad.chunk_checksums.pop_back();
  EXPECT_THAT(assembler.AddManifest(bad),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("field chunk_checksums")));
  bad = packed.manifest;
  bad.entries[1].offset = bad.total_bytes;
  EXPECT_THAT(
      assembler.AddManifest(bad),
      StatusIs(StatusCode::kInvalidArgument, HasSubstr("field entries[blocks.0.lora_b]: bytes [")));
  bad = packed.manifest;
  bad.entries[0].shape = {16, 41};
  EXPECT_THAT(assembler.AddManifest(bad),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("field entries[blocks.0.lora_a]: 2560 bytes for F32 [16,41]")));
  // A total beyond the limit (here 2^64 - 1, which as a tensor size would be -1: found by the
  // fuzzer) is refused before the assembly buffer is allocated.
  bad = packed.manifest;
  bad.total_bytes = ~uint64_t{0};
  EXPECT_THAT(assembler.AddManifest(bad),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("field total_bytes: 18446744073709551615 of snapshot")));

  ASSERT_OK(assembler.AddManifest(packed.manifest));
  WeightsChunkMsg beyond = packed.chunks[0];
  beyond.index = 99;
  EXPECT_THAT(assembler.AddChunk(beyond),
              StatusIs(StatusCode::kOutOfRange, HasSubstr("field index: chunk 99")));
}

TEST(SnapshotAssembler, AnEmptySnapshotIsCompleteWithItsManifest) {
  WeightsSnapshot empty;
  empty.run_id = "run-a";
  empty.version = 1;
  ASSERT_OK_AND_ASSIGN(PackedSnapshot packed, PackSnapshot(empty, 1024));
  EXPECT_TRUE(packed.chunks.empty());
  SnapshotAssembler assembler;
  ASSERT_OK(assembler.AddManifest(packed.manifest));
  ASSERT_TRUE(assembler.complete());
  ASSERT_OK_AND_ASSIGN(WeightsSnapshot got, assembler.TakeSnapshot());
  EXPECT_TRUE(got.tensors.empty());
}

// ---- Publisher and receiver over DDS ----

class SnapshotDdsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const uint32_t domain = UniqueDomainId();
    auto trainer = Participant::Create(TestOptions(domain, "student"));
    auto teacher = Participant::Create(TestOptions(domain, "teacher"));
    ASSERT_OK(trainer);
    ASSERT_OK(teacher);
    trainer_.emplace(std::move(trainer).value());
    teacher_.emplace(std::move(teacher).value());
    SnapshotOptions options;
    options.chunk_bytes = 1024;
    auto publisher =
        SnapshotPublisher::Create(*trainer_, kTeacherWeightsManifestTopic,
                                  kTeacherWeightsChunkTopic, kTeacherWeightsRequestTopic, options);
    ASSERT_OK(publisher);
    publisher_.emplace(std::move(publisher).value());
  }

  Result<SnapshotReceiver> MakeReceiver(std::chrono::milliseconds missing_timeout) {
    SnapshotReceiverOptions options;
    options.missing_timeout = missing_timeout;
    return SnapshotReceiver::Create(*teacher_, kTeacherWeightsManifestTopic,
                                    kTeacherWeightsChunkTopic, kTeacherWeightsRequestTopic, "run-a",
                                    options);
  }

  // Runs both sides' loops (as the teacher and trainer services would, here interleaved in one
  // thread) until the receiver returns a snapshot or `timeout` passes.
  std::optional<WeightsSnapshot> Exchange(SnapshotReceiver& receiver,
                                          std::chrono::milliseconds timeout) {
    auto waitset = WaitSet::Create(*teacher_);  // a waitset serves one participant
    EXPECT_OK(waitset);
    EXPECT_OK(receiver.AttachTo(*waitset));
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      EXPECT_OK(waitset->Wait(std::chrono::milliseconds(50)));
      auto polled = receiver.Poll();
      EXPECT_OK(polled);
      if (!polled.ok()) return std::nullopt;
      EXPECT_OK(publisher_->ServeRequests());
      if (polled->has_value()) return std::move(*polled);
    }
    return std::nullopt;
  }

  std::optional<Participant> trainer_;
  std::optional<Participant> teacher_;
  std::optional<SnapshotPublisher> publisher_;
};

TEST_F(SnapshotDdsTest, CorruptedChunkIsReRequestedAndTheCorrectSnapshotAssembled) {
  ASSERT_OK_AND_ASSIGN(auto receiver, MakeReceiver(std::chrono::seconds(5)));
  ASSERT_OK_AND_ASSIGN(auto trainer_waitset, WaitSet::Create(*trainer_));
  ASSERT_OK(publisher_->AttachTo(trainer_waitset));  // what the trainer service would wait on
  const WeightsSnapshot sent = MakeSnapshot(5, 12);
  FaultInjection fault;
  fault.corrupt_chunk = 2;
  ASSERT_OK(publisher_->PublishForTest(sent, fault));
  const auto start = std::chrono::steady_clock::now();
  std::optional<WeightsSnapshot> got = Exchange(receiver, std::chrono::seconds(10));
  ASSERT_TRUE(got.has_value());
  ExpectSameSnapshot(*got, sent);
  EXPECT_EQ(receiver.stats().corrupt_chunks, 1);
  EXPECT_EQ(receiver.stats().requested_chunks, 1);
  EXPECT_EQ(publisher_->resent_chunks(), 1);
  EXPECT_EQ(receiver.stats().applied, 1);
  // Re-requested at once, not after the 5 s missing timeout.
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(4));
}

TEST_F(SnapshotDdsTest, DroppedChunkIsReRequestedAfterTheMissingTimeout) {
  ASSERT_OK_AND_ASSIGN(auto receiver, MakeReceiver(std::chrono::milliseconds(200)));
  const WeightsSnapshot sent = MakeSnapshot(7, 30);
  FaultInjection fault;
  fault.drop_chunk = 0;
  const auto start = std::chrono::steady_clock::now();
  ASSERT_OK(publisher_->PublishForTest(sent, fault));
  std::optional<WeightsSnapshot> got = Exchange(receiver, std::chrono::seconds(10));
  ASSERT_TRUE(got.has_value());
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(200));
  ExpectSameSnapshot(*got, sent);
  EXPECT_EQ(receiver.stats().corrupt_chunks, 0);
  EXPECT_GE(receiver.stats().requested_chunks, 1);
  EXPECT_GE(publisher_->resent_chunks(), 1);
}

TEST_F(SnapshotDdsTest, LateJoinerGetsTheLastSnapshotAndStaleManifestsAreRejected) {
  // Published before the receiver exists: transient-local durability delivers it.
  const WeightsSnapshot v5 = MakeSnapshot(5, 12);
  ASSERT_OK(publisher_->Publish(v5));
  ASSERT_OK_AND_ASSIGN(auto receiver, MakeReceiver(std::chrono::seconds(5)));
  std::optional<WeightsSnapshot> got = Exchange(receiver, std::chrono::seconds(10));
  ASSERT_TRUE(got.has_value());
  ExpectSameSnapshot(*got, v5);

  // An older snapshot (a trainer restarted from an old state, say) is rejected and counted.
  ASSERT_OK(publisher_->Publish(MakeSnapshot(3, 40)));
  ASSERT_TRUE(testing::WaitUntil(
      [&] {
        auto polled = receiver.Poll();
        EXPECT_OK(polled);
        EXPECT_FALSE(polled.ok() && polled->has_value());
        return receiver.stats().stale_manifests == 1;
      },
      std::chrono::seconds(10)));
  EXPECT_EQ(receiver.stats().applied, 1);

  // A newer one is applied again.
  const WeightsSnapshot v6 = MakeSnapshot(6, 41, /*seed=*/9);
  ASSERT_OK(publisher_->Publish(v6));
  got = Exchange(receiver, std::chrono::seconds(10));
  ASSERT_TRUE(got.has_value());
  ExpectSameSnapshot(*got, v6);
}

TEST_F(SnapshotDdsTest, ReceiverIgnoresSnapshotsOfAnotherRun) {
  ASSERT_OK_AND_ASSIGN(auto receiver, MakeReceiver(std::chrono::seconds(5)));
  WeightsSnapshot foreign = MakeSnapshot(9, 9);
  foreign.run_id = "run-b";
  ASSERT_OK(publisher_->Publish(foreign));
  ASSERT_TRUE(testing::WaitUntil(
      [&] {
        auto polled = receiver.Poll();
        EXPECT_OK(polled);
        EXPECT_FALSE(polled.ok() && polled->has_value());
        // Every chunk and the manifest dropped.
        return receiver.stats().rejected_messages ==
               static_cast<int64_t>(publisher_->manifest().chunk_checksums.size()) + 1;
      },
      std::chrono::seconds(10)));
  EXPECT_FALSE(receiver.assembler().assembling().has_value());
}

TEST_F(SnapshotDdsTest, MultiMegabyteSnapshotInMegabyteChunks) {
  SnapshotOptions options;
  options.chunk_bytes = 1 << 20;
  ASSERT_OK_AND_ASSIGN(
      auto publisher,
      SnapshotPublisher::Create(*trainer_, "colon3r/test/BigManifest", "colon3r/test/BigChunk",
                                "colon3r/test/BigRequest", options));
  SnapshotReceiverOptions receiver_options;
  receiver_options.missing_timeout = std::chrono::seconds(5);
  ASSERT_OK_AND_ASSIGN(
      auto receiver,
      SnapshotReceiver::Create(*teacher_, "colon3r/test/BigManifest", "colon3r/test/BigChunk",
                               "colon3r/test/BigRequest", "run-a", receiver_options));
  ManualSeedCpu(21);
  WeightsSnapshot sent;
  sent.run_id = "run-a";
  sent.version = 1;
  sent.tensors = {{"a", at::randn({1000, 1000}, at::kFloat)}, {"b", at::randn({300, 1000})}};
  ASSERT_OK(publisher.Publish(sent));
  EXPECT_EQ(publisher.manifest().chunk_checksums.size(), 5u);  // 5.2 MB in 1 MiB chunks
  std::optional<WeightsSnapshot> got;
  ASSERT_TRUE(testing::WaitUntil(
      [&] {
        auto polled = receiver.Poll();
        EXPECT_OK(polled);
        if (polled.ok() && polled->has_value()) got = std::move(*polled);
        return got.has_value();
      },
      std::chrono::seconds(10)));
  ExpectSameSnapshot(*got, sent);
}

}  // namespace
}  // namespace colon3r::transport
