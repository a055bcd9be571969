// DDS Security over the real protocol: deploy/cyclonedds/secure.xml on top of loopback.xml with the
// test PKI of deploy/security/make_test_pki.sh (per-service permissions). Peers that must not share
// a configuration (a secure and a plain participant of one domain) are separate processes: the
// test binary re-executes itself as SecurityPeer.DISABLED_Run (selected by COLON3R_SECURITY_PEER).
// The wire test captures the loopback interface with tcpdump (root or CAP_NET_RAW).
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>

#include "colon3r/testing/dds_security.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/topic.hpp"
#include "transport_testing.hpp"

namespace colon3r::transport {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;
using testing::LoopbackProfile;
using testing::UniqueDomainId;
using testing::WaitUntil;

constexpr char kPeerEnv[] = "COLON3R_SECURITY_PEER";
constexpr char kIdentityEnv[] = "COLON3R_DDS_IDENTITY";
constexpr char kSecurityDirEnv[] = "COLON3R_SECURITY_DIR";

// Exit codes of a peer process.
constexpr int kPeerReceived = 0;         // reader: a window with the expected bytes arrived
constexpr int kPeerReceivedNothing = 10; // reader: none within its time
constexpr int kPeerSetupFailed = 20;     // participant / reader / writer creation failed

// How long a sample that is allowed through may take (security handshake on a loaded 2-core
// machine included), and how long the tests wait for one that must never come.
constexpr std::chrono::seconds kDeliveryTimeout{20};
constexpr std::chrono::seconds kSilence{4};

// The distinctive bytes of the test frames: "C3R-FRAME-BYTES!" repeated, 3 x 32 x 32 bytes.
constexpr char kPatternUnit[] = "C3R-FRAME-BYTES!";
std::string FramePattern() {
  std::string bytes;
  while (bytes.size() < 3 * 32 * 32) bytes += kPatternUnit;
  bytes.resize(3 * 32 * 32);
  return bytes;
}

// A TargetWindow whose images tensor [1,3,32,32] U8 holds FramePattern().
WindowMsg PatternWindow(const std::string& sequence, int64_t index) {
  const std::string bytes = FramePattern();
  at::Tensor images = at::empty({1, 3, 32, 32}, at::kByte);
  std::memcpy(images.data_ptr(), bytes.data(), bytes.size());
  WindowMsg window;
  window.run_id = "run-a";
  window.window_index = index;
  window.sequence = sequence;
  window.tensors = {{"images", images}};
  return window;
}

bool HasPatternImages(const WindowMsg& window) {
  const at::Tensor* images = FindTensor(window.tensors, "images");
  const std::string bytes = FramePattern();
  return images != nullptr && images->nbytes() == bytes.size() &&
         std::memcmp(images->data_ptr(), bytes.data(), bytes.size()) == 0;
}

// The test PKI, made once per build tree; the test fails naming the script's error otherwise.
std::string PkiDirOrFail() {
  std::string error;
  const std::string dir = colon3r::testing::TestPkiDir(&error);
  EXPECT_FALSE(dir.empty()) << error;
  return dir;
}

// Options of a participant of `domain`: secure with `identity` (the process's
// COLON3R_DDS_IDENTITY is set to it: Cyclone expands it when the domain is created, so each
// identity of one process needs its own domain), or plain loopback when `identity` is "".
ParticipantOptions Options(uint32_t domain, const std::string& identity, const std::string& pki) {
  ParticipantOptions options = testing::TestOptions(domain, identity.empty() ? "plain" : identity);
  if (!identity.empty()) {
    ::setenv(kIdentityEnv, identity.c_str(), 1);
    ::setenv(kSecurityDirEnv, pki.c_str(), 1);
    options.profile_xml_path = colon3r::testing::SecureLoopbackProfiles();
  }
  return options;
}

// A child process running SecurityPeer.DISABLED_Run: `role` is "read" or "read6" (takes
// TargetWindow, exits kPeerReceived after 1 / 6 pattern windows or kPeerReceivedNothing after
// `seconds`) or "write" (writes PatternWindow
// sequence = `identity` or "plain" every 100 ms for `seconds`), secure as `identity` or plain
// when "". SIGKILL'ed and reaped by the destructor if still running.
class SecurityPeer : public testing::SelfPeerProcess {
 public:
  SecurityPeer(const std::string& role, uint32_t domain, const std::string& identity,
               const std::string& pki, int seconds)
      : SelfPeerProcess(
            "SecurityPeer.DISABLED_Run",
            {std::string(kPeerEnv) + "=" + role + " " + std::to_string(domain) + " " +
                 std::to_string(seconds) + " " + (identity.empty() ? "-" : identity),
             std::string(kIdentityEnv) + "=" + (identity.empty() ? "unset" : identity),
             std::string(kSecurityDirEnv) + "=" + pki}) {}
};

// The peer side (see SecurityPeer). Exits with its code directly: its result is the exit status.
TEST(SecurityPeer, DISABLED_Run) {
  const char* spec = std::getenv(kPeerEnv);
  if (spec == nullptr) GTEST_SKIP() << "runs only as a peer process";
  std::istringstream in(spec);
  std::string role, identity;
  uint32_t domain = 0;
  int seconds = 0;
  in >> role >> domain >> seconds >> identity;
  if (identity == "-") identity.clear();
  auto fail = [&](const Status& status) {
    std::fprintf(stderr, "security peer %s (%s): %s\n", role.c_str(),
                 identity.empty() ? "plain" : identity.c_str(), status.ToString().c_str());
    std::fflush(stderr);
    std::_Exit(kPeerSetupFailed);
  };
  const char* pki = std::getenv(kSecurityDirEnv);
  auto participant = Participant::Create(Options(domain, identity, pki != nullptr ? pki : ""));
  if (!participant.ok()) fail(participant.status());
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
  if (role == "write") {
    auto writer = Writer<WindowMsg>::Create(*participant, kTargetWindowTopic, QosClass::kWork);
    if (!writer.ok()) fail(writer.status());
    for (int64_t i = 0; std::chrono::steady_clock::now() < until; ++i) {
      const Status written = writer->Write(PatternWindow(identity.empty() ? "plain" : identity, i));
      if (!written.ok()) fail(written);
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    std::_Exit(kPeerReceived);
  }
  auto reader = Reader<WindowMsg>::Create(*participant, kTargetWindowTopic, QosClass::kWork,
                                          "run-a");
  if (!reader.ok()) fail(reader.status());
  // "read": exit at the first pattern window; "read6": at the sixth, so that the writer's windows
  // keep going on the wire while this reader is matched (a capture that lost some datagrams to
  // a loaded machine still has others of the frames).
  const int wanted = role == "read6" ? 6 : 1;
  int received = 0;
  while (std::chrono::steady_clock::now() < until) {
    auto taken = reader->Take();
    if (!taken.ok()) fail(taken.status());
    for (const WindowMsg& window : *taken) {
      if (HasPatternImages(window) && ++received >= wanted) std::_Exit(kPeerReceived);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  std::_Exit(kPeerReceivedNothing);
}

// Writes PatternWindow every 100 ms until `done` holds; false (and a test failure) on a write
// error.
bool WriteUntil(Writer<WindowMsg>& writer, const std::function<bool()>& done,
                std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (int64_t i = 0; !done() && std::chrono::steady_clock::now() < deadline; ++i) {
    const Status written = writer.Write(PatternWindow("secure", i));
    EXPECT_OK(written);
    if (!written.ok()) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return done();
}

TEST(DdsSecurity, APlainReaderGetsNothingOfASecureWriterThatASecureReaderGets) {
  const std::string pki = PkiDirOrFail();
  ASSERT_FALSE(pki.empty());
  const uint32_t domain = UniqueDomainId();
  ASSERT_OK_AND_ASSIGN(auto participant, Participant::Create(Options(domain, "ingest", pki)));
  ASSERT_OK_AND_ASSIGN(auto writer, Writer<WindowMsg>::Create(participant, kTargetWindowTopic,
                                                              QosClass::kWork));
  // The teacher may read target windows: the control that shows the writer does deliver.
  SecurityPeer secure_reader("read", domain, "teacher", pki,
                             static_cast<int>(kDeliveryTimeout.count()));
  SecurityPeer plain_reader("read", domain, "", pki, static_cast<int>(kSilence.count()));
  ASSERT_TRUE(secure_reader.started() && plain_reader.started());
  const auto t0 = std::chrono::steady_clock::now();
  int most_matched = 0;
  EXPECT_TRUE(WriteUntil(
      writer,
      [&] {
        auto matched = writer.MatchedReaders();
        if (matched.ok()) most_matched = std::max(most_matched, *matched);
        return secure_reader.Exited().has_value() &&
               std::chrono::steady_clock::now() - t0 > kSilence + std::chrono::seconds(1);
      },
      kDeliveryTimeout + kSilence));
  EXPECT_EQ(secure_reader.WaitForExit(std::chrono::seconds(1)), kPeerReceived)
      << "the secure reader (identity teacher) got no window of the secure writer (ingest)";
  EXPECT_EQ(plain_reader.WaitForExit(std::chrono::seconds(5)), kPeerReceivedNothing)
      << "a participant without a certificate received a window of a secure writer on "
      << kTargetWindowTopic;
  // Only the secure reader was ever matched: the plain participant is not even discovered.
  EXPECT_EQ(most_matched, 1);
}

TEST(DdsSecurity, ASecureReaderGetsNothingOfAPlainWriterButGetsASecureOne) {
  const std::string pki = PkiDirOrFail();
  ASSERT_FALSE(pki.empty());
  const uint32_t domain = UniqueDomainId();
  ASSERT_OK_AND_ASSIGN(auto participant, Participant::Create(Options(domain, "teacher", pki)));
  ASSERT_OK_AND_ASSIGN(auto reader, Reader<WindowMsg>::Create(participant, kTargetWindowTopic,
                                                              QosClass::kWork, "run-a"));
  const int seconds = static_cast<int>((kDeliveryTimeout + kSilence).count());
  SecurityPeer plain_writer("write", domain, "", pki, seconds);
  SecurityPeer secure_writer("write", domain, "ingest", pki, seconds);
  ASSERT_TRUE(plain_writer.started() && secure_writer.started());
  std::map<std::string, int> by_sequence;
  const auto t0 = std::chrono::steady_clock::now();
  WaitUntil(
      [&] {
        auto taken = reader.Take();
        EXPECT_OK(taken);
        if (taken.ok()) {
          for (const WindowMsg& window : *taken) ++by_sequence[window.sequence];
        }
        return by_sequence["ingest"] > 0 && std::chrono::steady_clock::now() - t0 > kSilence;
      },
      kDeliveryTimeout + kSilence);
  EXPECT_GT(by_sequence["ingest"], 0) << "no window of the secure writer (identity ingest)";
  EXPECT_EQ(by_sequence["plain"], 0)
      << "a secure reader took windows of a writer without a certificate on "
      << kTargetWindowTopic;
  ASSERT_OK_AND_ASSIGN(const int matched, reader.MatchedWriters());
  EXPECT_EQ(matched, 1) << "only the secure writer may be matched";
}

// The refusal names the topic and Cyclone's security return code.
auto RefusedBySecurity(const std::string& topic) {
  return StatusIs(StatusCode::kFailedPrecondition,
                  AllOf(HasSubstr(topic), HasSubstr("Not Allowed By Security")));
}

TEST(DdsSecurity, MonitorMayReadButNotWriteAndNeverTouchWeights) {
  const std::string pki = PkiDirOrFail();
  ASSERT_FALSE(pki.empty());
  ASSERT_OK_AND_ASSIGN(auto participant,
                       Participant::Create(Options(UniqueDomainId(), "monitor", pki)));
  EXPECT_OK(Reader<HeartbeatMsg>::Create(participant, kHeartbeatTopic, QosClass::kStatus, "run-a")
                .status());
  EXPECT_OK(Reader<GateDecisionMsg>::Create(participant, kGateLogTopic, QosClass::kState, "run-a")
                .status());
  EXPECT_THAT(Writer<HeartbeatMsg>::Create(participant, kHeartbeatTopic, QosClass::kStatus).status(),
              RefusedBySecurity(kHeartbeatTopic));
  EXPECT_THAT(
      Writer<WeightsChunkMsg>::Create(participant, kTeacherWeightsChunkTopic, QosClass::kState)
          .status(),
      RefusedBySecurity(kTeacherWeightsChunkTopic));
  EXPECT_THAT(Reader<WeightsManifestMsg>::Create(participant, kTeacherWeightsManifestTopic,
                                                 QosClass::kState, "run-a")
                  .status(),
              RefusedBySecurity(kTeacherWeightsManifestTopic));
  EXPECT_THAT(Reader<WindowMsg>::Create(participant, kTargetWindowTopic, QosClass::kWork, "run-a")
                  .status(),
              RefusedBySecurity(kTargetWindowTopic));
}

TEST(DdsSecurity, IngestMayWriteWindowsButNotWeightsNorReadWindows) {
  const std::string pki = PkiDirOrFail();
  ASSERT_FALSE(pki.empty());
  ASSERT_OK_AND_ASSIGN(auto participant,
                       Participant::Create(Options(UniqueDomainId(), "ingest", pki)));
  EXPECT_OK(Writer<WindowMsg>::Create(participant, kTargetWindowTopic, QosClass::kWork).status());
  EXPECT_OK(Writer<WindowMsg>::Create(participant, kSourceWindowTopic, QosClass::kWork).status());
  EXPECT_THAT(Writer<WeightsManifestMsg>::Create(participant, kTeacherWeightsManifestTopic,
                                                 QosClass::kState)
                  .status(),
              RefusedBySecurity(kTeacherWeightsManifestTopic));
  EXPECT_THAT(
      Writer<WeightsChunkMsg>::Create(participant, kTeacherWeightsChunkTopic, QosClass::kState)
          .status(),
      RefusedBySecurity(kTeacherWeightsChunkTopic));
  EXPECT_THAT(Reader<WindowMsg>::Create(participant, kTargetWindowTopic, QosClass::kWork, "run-a")
                  .status(),
              RefusedBySecurity(kTargetWindowTopic));
}

TEST(DdsSecurity, TheTrainerMayWriteWeightsAndStatsButNotWindowsNorDecisions) {
  const std::string pki = PkiDirOrFail();
  ASSERT_FALSE(pki.empty());
  ASSERT_OK_AND_ASSIGN(auto participant,
                       Participant::Create(Options(UniqueDomainId(), "student", pki)));
  EXPECT_OK(
      Writer<WeightsChunkMsg>::Create(participant, kTeacherWeightsChunkTopic, QosClass::kState)
          .status());
  EXPECT_OK(Writer<GateStatsMsg>::Create(participant, kGateStatsTopic, QosClass::kControl).status());
  EXPECT_THAT(Writer<WindowMsg>::Create(participant, kTargetWindowTopic, QosClass::kWork).status(),
              RefusedBySecurity(kTargetWindowTopic));
  EXPECT_THAT(
      Writer<GateDecisionMsg>::Create(participant, kGateDecisionTopic, QosClass::kControl).status(),
      RefusedBySecurity(kGateDecisionTopic));
}

// tcpdump -i lo of one domain's UDP ports (Cyclone's default mapping: 7400 + 250 * domain + up to
// 249) into a pcap file; stopped (SIGINT, so that it flushes) and reaped by Stop / the destructor.
class LoopbackCapture {
 public:
  LoopbackCapture(const std::string& pcap, const std::string& log, uint32_t domain)
      : log_(log) {
    const int base = 7400 + 250 * static_cast<int>(domain);
    // -B 65536: a 64 MiB kernel capture buffer (the default 2 MiB overflows while a loaded
    // machine keeps tcpdump off the CPU, and the dropped datagrams are exactly the frame's).
    std::vector<std::string> args = {"tcpdump", "-i", "lo", "-n", "-U", "-s", "0", "-B", "65536",
                                     "-w", "-", "udp", "portrange",
                                     std::to_string(base) + "-" + std::to_string(base + 249)};
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    // Written through our descriptor: tcpdump may drop root before it would open a -w file.
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, pcap.c_str(),
                                     O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, log.c_str(),
                                     O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (posix_spawnp(&pid_, "tcpdump", &actions, nullptr, argv.data(), environ) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&actions);
  }
  ~LoopbackCapture() { (void)Stop(); }
  LoopbackCapture(const LoopbackCapture&) = delete;
  LoopbackCapture& operator=(const LoopbackCapture&) = delete;

  // Whether tcpdump reported that it listens (within `timeout`); false when it exited first
  // (no permission to capture) or said nothing.
  bool WaitListening(std::chrono::milliseconds timeout) {
    return WaitUntil(
        [&] {
          if (Log().find("listening on") != std::string::npos) return true;
          int status = 0;
          if (pid_ > 0 && ::waitpid(pid_, &status, WNOHANG) == pid_) pid_ = -1;
          return pid_ <= 0;
        },
        timeout) &&
           pid_ > 0;
  }
  // Stops tcpdump; true when it exited 0 (after SIGINT: the capture is complete).
  bool Stop() {
    if (pid_ <= 0) return false;
    ::kill(pid_, SIGINT);
    int status = 0;
    const bool exited =
        WaitUntil([&] { return ::waitpid(pid_, &status, WNOHANG) == pid_; }, std::chrono::seconds(5));
    if (!exited) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, &status, 0);
    }
    pid_ = -1;
    return exited && WIFEXITED(status) && WEXITSTATUS(status) == 0;
  }
  std::string Log() const {
    std::ifstream in(log_);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
  }

 private:
  std::string log_;
  pid_t pid_ = -1;
};

bool TcpdumpInstalled() {
  return colon3r::testing::RunCommand("command -v tcpdump").exit_code == 0;
}

struct WireCapture {
  std::string pcap;       // the captured bytes
  bool delivered = false; // the reader peer got the frame (so it crossed the wire)
  std::string tcpdump_log;  // its stderr: "N packets dropped by kernel", ...
};

// One frame from this process (identity ingest, or plain) to a reader peer process (teacher, or
// plain) on a fresh domain, captured on lo while it crosses.
void CaptureOneFrame(const std::string& identity, const std::string& reader_identity,
                     const std::string& pki, const colon3r::testing::TempDir& dir,
                     WireCapture* out) {
  const uint32_t domain = UniqueDomainId();
  const std::string name = identity.empty() ? "plain" : "secure";
  LoopbackCapture capture(dir.File(name + ".pcap"), dir.File(name + ".tcpdump.log"), domain);
  ASSERT_TRUE(capture.WaitListening(std::chrono::seconds(10)))
      << "tcpdump cannot capture on lo (needs root or CAP_NET_RAW; the CI runs as root): "
      << capture.Log();
  ASSERT_OK_AND_ASSIGN(auto participant, Participant::Create(Options(domain, identity, pki)));
  ASSERT_OK_AND_ASSIGN(auto writer, Writer<WindowMsg>::Create(participant, kTargetWindowTopic,
                                                              QosClass::kWork));
  SecurityPeer reader("read6", domain, reader_identity, pki,
                      static_cast<int>(kDeliveryTimeout.count()));
  ASSERT_TRUE(reader.started());
  WriteUntil(writer, [&] { return reader.Exited().has_value(); }, kDeliveryTimeout);
  out->delivered = reader.WaitForExit(std::chrono::seconds(1)) == kPeerReceived;
  // A few more windows while the reader's participant still counts as matched (its lease runs),
  // so that a datagram the kernel dropped from the capture buffer under load does not decide.
  int more = 0;
  WriteUntil(writer, [&] { return ++more > 5; }, std::chrono::seconds(2));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(capture.Stop()) << "tcpdump did not stop cleanly: " << capture.Log();
  std::ifstream in(dir.File(name + ".pcap"), std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  out->pcap = bytes.str();
  out->tcpdump_log = capture.Log();
}

// Once disabled: in a full parallel ctest run the plain control's capture (47 KB, frame delivered)
// was seen three times without the frame's bytes. The cause: the reader exited at its first
// sample, so the writer's later windows had no matched reader and never went on the wire, and the
// one datagram train that did could be dropped by tcpdump's 2 MiB kernel buffer while the loaded
// machine kept tcpdump off the CPU. Now the reader takes six windows and the buffer is 64 MiB.
TEST(DdsSecurity, NoFrameBytesAppearInClearOnTheWireButDoWithoutSecurity) {
  if (!TcpdumpInstalled()) {
    GTEST_SKIP() << "tcpdump is not installed (tools/setup.sh installs it): the wire cannot be "
                    "checked here";
  }
  const std::string pki = PkiDirOrFail();
  ASSERT_FALSE(pki.empty());
  colon3r::testing::TempDir dir;
  // 64 bytes of the pattern: a frame's bytes, not a coincidence of ciphertext or headers.
  const std::string needle = FramePattern().substr(0, 64);

  // Each run up to 3 times: on a loaded machine a peer may start after the delivery timeout, or
  // the kernel may drop datagrams from the capture buffer. That is the environment, not the
  // property: a run that never works still fails, and the secure assertions below are checked on
  // a run whose frame was delivered.
  WireCapture plain;
  for (int attempt = 0; attempt < 3; ++attempt) {
    ASSERT_NO_FATAL_FAILURE(CaptureOneFrame("", "", pki, dir, &plain));
    if (plain.delivered && plain.pcap.find(needle) != std::string::npos) break;
  }
  ASSERT_TRUE(plain.delivered) << "the plain reader got no frame: the control run failed";
  // The control: the capture sees the frame's bytes when nothing protects them.
  ASSERT_NE(plain.pcap.find(needle), std::string::npos)
      << "the frame's bytes are not in the capture of the plain run (" << plain.pcap.size()
      << " bytes): the capture does not see the traffic, so the secure run proves nothing; "
      << "tcpdump said: " << plain.tcpdump_log;

  WireCapture secure;
  for (int attempt = 0; attempt < 3 && !secure.delivered; ++attempt) {
    ASSERT_NO_FATAL_FAILURE(CaptureOneFrame("ingest", "teacher", pki, dir, &secure));
  }
  ASSERT_TRUE(secure.delivered) << "the secure reader (teacher) got no frame of ingest";
  EXPECT_GT(secure.pcap.size(), FramePattern().size())
      << "the secure capture holds less than one frame's size: it missed the traffic";
  EXPECT_EQ(secure.pcap.find(needle), std::string::npos)
      << "frame bytes in clear on the wire under deploy/cyclonedds/secure.xml (topic "
      << kTargetWindowTopic << ")";
  // Nor a shorter run of it (one 16-byte unit): AES-GCM leaves no plaintext at all.
  EXPECT_EQ(secure.pcap.find(kPatternUnit), std::string::npos);
}

}  // namespace
}  // namespace colon3r::transport
