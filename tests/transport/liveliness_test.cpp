// Liveliness of the status class and the real wire between processes: the test binary re-executes
// itself as a peer process (TransportPeer.DISABLED_Run, selected by COLON3R_TRANSPORT_PEER), so
// that samples cross the loopback interface (fragmented, with the profile's socket buffers) and a
// SIGKILL'ed writer can only be detected through its lease.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/topic.hpp"
#include "colon3r/transport/waitset.hpp"
#include "transport_testing.hpp"

namespace colon3r::transport {
namespace {

using testing::TakeAtLeast;
using testing::TestOptions;
using testing::UniqueDomainId;
using testing::WaitUntil;

constexpr char kPeerEnv[] = "COLON3R_TRANSPORT_PEER";
constexpr char kEchoIn[] = "colon3r/test/EchoIn";
constexpr char kEchoOut[] = "colon3r/test/EchoOut";
constexpr char kFlood[] = "colon3r/test/Flood";
constexpr int64_t kFloodSampleBytes = 1 << 20;

// A child process running TransportPeer.DISABLED_Run in `mode` (testing::SelfPeerProcess).
class PeerProcess : public testing::SelfPeerProcess {
 public:
  PeerProcess(const std::string& mode, uint32_t domain)
      : SelfPeerProcess("TransportPeer.DISABLED_Run",
                        {std::string(kPeerEnv) + "=" + mode + " " + std::to_string(domain)}) {}
};

// The peer side. Modes: "heartbeat" (writes one heartbeat, then idles until killed), "echo"
// (writes every window of EchoIn back on EchoOut until a Control "stop") and "flood" (writes
// 1 MiB windows numbered 0, 1, ... on Flood as fast as the transport lets it until killed).
TEST(TransportPeer, DISABLED_Run) {
  const char* spec = std::getenv(kPeerEnv);
  if (spec == nullptr) GTEST_SKIP() << "runs only as a peer process";
  std::istringstream in(spec);
  std::string mode;
  uint32_t domain = 0;
  in >> mode >> domain;
  ASSERT_OK_AND_ASSIGN(auto participant, Participant::Create(TestOptions(domain, "peer-" + mode)));
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  if (mode == "heartbeat") {
    ASSERT_OK_AND_ASSIGN(
        auto writer, Writer<HeartbeatMsg>::Create(participant, kHeartbeatTopic, QosClass::kStatus));
    ASSERT_OK(writer.WaitForReaders(1, std::chrono::seconds(30)));
    ASSERT_OK(writer.Write(HeartbeatMsg{"run-a", "peer", ::getpid(), "running", 0, 0}));
    while (std::chrono::steady_clock::now() < give_up) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return;
  }
  if (mode == "flood") {
    ASSERT_OK_AND_ASSIGN(auto writer,
                         Writer<WindowMsg>::Create(participant, kFlood, QosClass::kWork));
    ASSERT_OK(writer.WaitForReaders(1, std::chrono::seconds(30)));
    WindowMsg window;
    window.run_id = "run-a";
    window.tensors = {{"images", at::full({kFloodSampleBytes / 4}, 0.5f)}};
    while (std::chrono::steady_clock::now() < give_up) {
      ASSERT_OK(writer.Write(window));
      ++window.window_index;
    }
    return;
  }
  ASSERT_EQ(mode, "echo");
  ASSERT_OK_AND_ASSIGN(auto windows,
                       Reader<WindowMsg>::Create(participant, kEchoIn, QosClass::kWork, "run-a"));
  ASSERT_OK_AND_ASSIGN(auto echo,
                       Writer<WindowMsg>::Create(participant, kEchoOut, QosClass::kWork));
  ASSERT_OK_AND_ASSIGN(auto control, Reader<ControlMsg>::Create(participant, kControlTopic,
                                                                QosClass::kControl, "run-a"));
  ASSERT_OK_AND_ASSIGN(auto waitset, WaitSet::Create(participant));
  ASSERT_OK(waitset.Attach(windows));
  ASSERT_OK(waitset.Attach(control));
  while (std::chrono::steady_clock::now() < give_up) {
    ASSERT_OK(waitset.Wait(std::chrono::milliseconds(200)).status());
    ASSERT_OK_AND_ASSIGN(auto received, windows.Take());
    // Re-published straight from the loaned samples (zero-copy on both of our sides).
    for (const WindowMsg& window : received) ASSERT_OK(echo.Write(window));
    ASSERT_OK_AND_ASSIGN(auto commands, control.Take());
    for (const ControlMsg& command : commands) {
      if (command.command == "stop") return;
    }
  }
  FAIL() << "echo peer: no stop command within 60 s";
}

TEST(Liveliness, AliveWritersCountsAWriterAndDropsWhenItsParticipantIsDeleted) {
  const uint32_t domain = UniqueDomainId();
  ASSERT_OK_AND_ASSIGN(auto monitor, Participant::Create(TestOptions(domain, "monitor")));
  ASSERT_OK_AND_ASSIGN(auto heartbeats, Reader<HeartbeatMsg>::Create(monitor, kHeartbeatTopic,
                                                                     QosClass::kStatus, "run-a"));
  auto alive = [&] {
    auto count = heartbeats.AliveWriters();
    EXPECT_OK(count);
    return count.ok() ? *count : -1;
  };
  EXPECT_EQ(alive(), 0);
  {
    ASSERT_OK_AND_ASSIGN(auto service, Participant::Create(TestOptions(domain, "teacher")));
    ASSERT_OK_AND_ASSIGN(auto writer,
                         Writer<HeartbeatMsg>::Create(service, kHeartbeatTopic, QosClass::kStatus));
    ASSERT_OK(writer.Write(HeartbeatMsg{"run-a", "teacher", ::getpid(), "running", 3, 0}));
    ASSERT_TRUE(WaitUntil([&] { return alive() == 1; }, std::chrono::seconds(5)));
    auto got = TakeAtLeast(monitor, heartbeats, 1, std::chrono::seconds(5));
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].service, "teacher");
    ASSERT_OK_AND_ASSIGN(const int matched, heartbeats.MatchedWriters());
    EXPECT_EQ(matched, 1);
  }  // the service's writer and participant are deleted
  const auto deleted = std::chrono::steady_clock::now();
  ASSERT_TRUE(WaitUntil([&] { return alive() == 0; }, kStatusLease));
  EXPECT_LT(std::chrono::steady_clock::now() - deleted, kStatusLease);
}

TEST(Liveliness, KilledPeerProcessIsNotAliveWithinTheLease) {
  const uint32_t domain = UniqueDomainId();
  ASSERT_OK_AND_ASSIGN(auto monitor, Participant::Create(TestOptions(domain, "monitor")));
  ASSERT_OK_AND_ASSIGN(auto heartbeats, Reader<HeartbeatMsg>::Create(monitor, kHeartbeatTopic,
                                                                     QosClass::kStatus, "run-a"));
  auto alive = [&] {
    auto count = heartbeats.AliveWriters();
    EXPECT_OK(count);
    return count.ok() ? *count : -1;
  };
  PeerProcess peer("heartbeat", domain);
  ASSERT_TRUE(peer.started());
  ASSERT_TRUE(WaitUntil([&] { return alive() == 1; }, std::chrono::seconds(20)))
      << "the heartbeat peer never became alive";
  auto got = TakeAtLeast(monitor, heartbeats, 1, std::chrono::seconds(10));
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].service, "peer");

  peer.Kill();  // no goodbye: only the lease can tell
  const auto killed = std::chrono::steady_clock::now();
  ASSERT_TRUE(WaitUntil([&] { return alive() == 0; }, kStatusLease + std::chrono::seconds(2)));
  const auto detected = std::chrono::steady_clock::now() - killed;
  RecordProperty(
      "detected_ms",
      std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(detected).count()));
  EXPECT_LE(detected, kStatusLease + std::chrono::milliseconds(500));
}

TEST(Liveliness, TwentyMegabyteWindowCrossesProcessesAndComesBackBitExact) {
  const uint32_t domain = UniqueDomainId();
  ASSERT_OK_AND_ASSIGN(auto participant, Participant::Create(TestOptions(domain, "ingest")));
  ASSERT_OK_AND_ASSIGN(auto out, Writer<WindowMsg>::Create(participant, kEchoIn, QosClass::kWork));
  ASSERT_OK_AND_ASSIGN(auto back,
                       Reader<WindowMsg>::Create(participant, kEchoOut, QosClass::kWork, "run-a"));
  ASSERT_OK_AND_ASSIGN(auto control,
                       Writer<ControlMsg>::Create(participant, kControlTopic, QosClass::kControl));
  PeerProcess peer("echo", domain);
  ASSERT_TRUE(peer.started());
  ASSERT_OK(out.WaitForReaders(1, std::chrono::seconds(20)));
  ASSERT_OK(control.WaitForReaders(1, std::chrono::seconds(20)));
  ASSERT_TRUE(WaitUntil(
      [&] {
        auto matched = back.MatchedWriters();
        return matched.ok() && *matched == 1;
      },
      std::chrono::seconds(20)));

  ManualSeedCpu(31);
  WindowMsg window;
  window.run_id = "run-a";
  window.update = 2;
  window.sequence = "sigmoid_t3_b";
  // 6 x 3 x 518 x 518 F32 = 19.3 MB, as a window's images.
  window.tensors = {{"images", at::rand({6, 3, 518, 518}, at::kFloat)},
                    {"intrinsics", at::randn({6, 3, 3}, at::kDouble)}};
  const auto start = std::chrono::steady_clock::now();
  ASSERT_OK(out.Write(window));
  auto got = TakeAtLeast(participant, back, 1, std::chrono::seconds(30));
  const auto round_trip = std::chrono::steady_clock::now() - start;
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].sequence, "sigmoid_t3_b");
  ASSERT_EQ(got[0].tensors.size(), 2u);
  EXPECT_TRUE(at::equal(got[0].tensors[0].second, window.tensors[0].second));
  EXPECT_TRUE(at::equal(got[0].tensors[1].second, window.tensors[1].second));
  RecordProperty(
      "round_trip_ms",
      std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(round_trip).count()));

  ASSERT_OK(control.Write(ControlMsg{"run-a", "stop", 0, ""}));
  EXPECT_EQ(peer.WaitForExit(std::chrono::seconds(20)), 0);
}

#if defined(__has_feature)
#if __has_feature(address_sanitizer)
#define COLON3R_UNDER_ASAN 1
#endif
#endif

// Resident memory of this process in bytes (VmRSS), 0 when unknown.
int64_t ResidentBytes() {
  std::ifstream status("/proc/self/status");
  std::string key;
  int64_t kib = 0;
  while (status >> key) {
    if (key == "VmRSS:") {
      status >> kib;
      return kib * 1024;
    }
    status.ignore(4096, '\n');
  }
  return 0;
}

// A publisher in another process flooding a work topic with 1 MiB samples while the subscriber
// does not take: the subscriber's memory stays bounded by the work class's resource limit (the
// writer is held back, nothing piles up), no sample is lost, and the flow resumes once it takes.
TEST(Load, AFloodingPublisherDoesNotGrowASubscriberThatIsNotTaking) {
#if defined(__SANITIZE_ADDRESS__) || defined(COLON3R_UNDER_ASAN)
  GTEST_SKIP() << "under AddressSanitizer freed memory stays in its quarantine: the resident size "
                  "says nothing about what the reader holds (the ordinary build runs this test)";
#endif
  const uint32_t domain = UniqueDomainId();
  ASSERT_OK_AND_ASSIGN(auto participant, Participant::Create(TestOptions(domain, "subscriber")));
  ASSERT_OK_AND_ASSIGN(auto reader,
                       Reader<WindowMsg>::Create(participant, kFlood, QosClass::kWork, "run-a"));
  PeerProcess flood("flood", domain);
  ASSERT_TRUE(flood.started());
  std::vector<int64_t> indices;
  auto take = [&] {
    auto got = reader.Take();
    if (got.ok()) {
      for (const WindowMsg& w : *got) indices.push_back(w.window_index);
    }
    return got.ok() ? got->size() : size_t{0};
  };
  ASSERT_TRUE(WaitUntil([&] { return take() > 0; }, std::chrono::seconds(30)))
      << "no sample from the flooding peer";
  const int64_t before = ResidentBytes();
  std::this_thread::sleep_for(std::chrono::seconds(3));  // not taking while it floods
  const int64_t growth = ResidentBytes() - before;
  // The reader's limit plus what is in flight in Cyclone's receive path (socket buffer and
  // defragmentation of the next samples). (Counting what one Take returns says nothing: taking
  // frees room, and delivery refills it while the take runs.)
  const int64_t bound = 2 * kWorkReaderMaxSamples * kFloodSampleBytes;
  std::printf("flood: resident growth %.1f MiB in 3 s not taking (bound %.1f MiB)\n",
              growth / 1048576.0, bound / 1048576.0);
  EXPECT_LT(growth, bound);
  take();
  // Once taking resumes: more samples, numbered without a gap (reliable: held back, not dropped).
  ASSERT_TRUE(WaitUntil(
      [&] {
        take();
        return static_cast<int>(indices.size()) >= 3 * kWorkReaderMaxSamples;
      },
      std::chrono::seconds(30)));
  for (size_t i = 0; i < indices.size(); ++i) {
    ASSERT_EQ(indices[i], indices[0] + static_cast<int64_t>(i)) << "sample " << i;
  }
  flood.Kill();
}

}  // namespace
}  // namespace colon3r::transport
