// colon3r-ingest's live path as its own process over real DDS (a private loopback domain per
// test): a simulated video played at a set frame rate on a node without training data (a
// mapping-only node), read back by a plain Reader<WindowMsg> of colon3r/LiveWindow; and a looping
// source stopped by SIGTERM, which must still publish its end-of-stream marker and exit.
#include <ATen/ATen.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "cli_test_util.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/transport/messages.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/participant.hpp"
#include "colon3r/transport/qos.hpp"
#include "colon3r/transport/topic.hpp"

namespace colon3r {
namespace {

namespace fs = std::filesystem;
using ::colon3r::testing::Cli;
using ::colon3r::testing::CommandResult;
using ::colon3r::testing::RunCommand;
using ::colon3r::testing::TempDir;
using ::testing::HasSubstr;
using Clock = std::chrono::steady_clock;

constexpr int kFrames = 16;
constexpr int kWindowFrames = 4;
constexpr int kStride = 2;
constexpr double kFps = 40;
constexpr char kRunId[] = "live-test";

uint32_t Domain(int salt) { return 20 + static_cast<uint32_t>((getpid() * 11 + salt) % 200); }

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string IngestBinary() {
  return (fs::path(COLON3R_CLI).parent_path() / "colon3r-ingest").string();
}

// Every window and the end marker of one live stream, as a reader of colon3r/LiveWindow sees it.
struct Received {
  std::vector<transport::WindowMsg> windows;
  std::optional<transport::WindowMsg> end;
};

class LiveIngestTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const CommandResult r = RunCommand(
        Cli("simulate --domain invivo --format video --frames " + std::to_string(kFrames) +
            " --seed 4 --size 112x84 --out " + dir_.File("invivo")),
        true);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    ASSERT_TRUE(fs::exists(dir_.File("invivo/video.avi")));
  }

  std::string WriteConfig(int salt, const std::string& live) {
    domain_ = Domain(salt);
    const std::string path = dir_.File("live.pbtxt");
    std::ofstream out(path);
    out << "logging { level: \"info\" }\nwindow { frames: " << kWindowFrames << " }\n"
        << "model { preset: \"tiny\" image_size: 56 }\n"
        << "map { stride: " << kStride << " }\n"
        << "run { dir: \"" << dir_.File("run") << "\" threads: 1 }\n"
        << "pipeline { domain_id: " << domain_ << " run_id: \"" << kRunId << "\" profile: \""
        << COLON3R_SOURCE_DIR << "/deploy/cyclonedds/loopback.xml\" startup_timeout_s: 20\n"
        << "  live { kind: \"video_file\" uri: \"" << dir_.File("invivo/video.avi")
        << "\" fps: " << kFps << " " << live << " } }\n";
    return path;
  }

  Result<transport::Participant> Join() const {
    transport::ParticipantOptions po;
    po.domain_id = domain_;
    po.profile_xml_path = std::string(COLON3R_SOURCE_DIR) + "/deploy/cyclonedds/loopback.xml";
    po.service_name = "live-test-reader";
    return transport::Participant::Create(po);
  }

  // Takes samples until the end marker arrives, `until` says stop, or 60 s pass.
  template <typename Until>
  static Received Read(transport::Reader<transport::WindowMsg>& reader, Until until) {
    Received got;
    const auto deadline = Clock::now() + std::chrono::seconds(60);
    while (!got.end && Clock::now() < deadline && !until(got)) {
      auto samples = reader.Take();
      EXPECT_TRUE(samples.ok()) << samples.status().ToString();
      if (!samples.ok()) break;
      for (transport::WindowMsg& m : *samples) {
        if (m.slot < 0) {
          got.end = std::move(m);
        } else {
          got.windows.push_back(std::move(m));
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return got;
  }

  TempDir dir_;
  uint32_t domain_ = 0;
};

const at::Tensor& Tensor(const transport::WindowMsg& m, const std::string& name) {
  const at::Tensor* t = transport::FindTensor(m.tensors, name);
  static const at::Tensor kNone;
  EXPECT_NE(t, nullptr) << "window " << m.window_index << " has no tensor " << name;
  return t != nullptr ? *t : kNone;
}

// One window's tensors as documented in live_ingest.hpp; its frame ids.
std::vector<int64_t> CheckWindow(const transport::WindowMsg& m) {
  EXPECT_EQ(m.run_id, kRunId);
  EXPECT_EQ(m.update, 0);
  EXPECT_EQ(m.slot, 0);
  EXPECT_EQ(m.sequence, "invivo");
  const at::Tensor& images = Tensor(m, "images");
  const at::Tensor& ids = Tensor(m, "frame_ids");
  const at::Tensor& stamps = Tensor(m, "timestamps");
  const at::Tensor& capture = Tensor(m, "capture_ns");
  const at::Tensor& published = Tensor(m, "published_ns");
  if (!images.defined() || !ids.defined() || !stamps.defined() || !capture.defined() ||
      !published.defined()) {
    return {};
  }
  EXPECT_EQ(images.scalar_type(), at::kFloat);
  EXPECT_EQ(images.sizes(), (at::IntArrayRef{kWindowFrames, 3, 42, 56}));
  EXPECT_GE(images.min().item<float>(), 0.0f);
  EXPECT_LE(images.max().item<float>(), 1.0f);
  EXPECT_EQ(ids.scalar_type(), at::kLong);
  EXPECT_EQ(stamps.scalar_type(), at::kDouble);
  EXPECT_EQ(capture.scalar_type(), at::kLong);
  EXPECT_EQ(published.sizes(), (at::IntArrayRef{1}));
  std::vector<int64_t> frame_ids(ids.data_ptr<int64_t>(), ids.data_ptr<int64_t>() + ids.numel());
  EXPECT_EQ(static_cast<int>(frame_ids.size()), kWindowFrames);
  EXPECT_EQ(m.start, frame_ids.front());
  for (size_t i = 0; i < frame_ids.size(); ++i) {
    if (i > 0) {
      EXPECT_GT(frame_ids[i], frame_ids[i - 1]);
    }
    EXPECT_NEAR(stamps.data_ptr<double>()[i], static_cast<double>(frame_ids[i]) / kFps, 1e-12);
    EXPECT_LE(capture.data_ptr<int64_t>()[i], published.data_ptr<int64_t>()[0]);
  }
  return frame_ids;
}

TEST_F(LiveIngestTest, AVideoFileStreamsOverlappingWindowsAndAnEndMarkerOnAMappingOnlyNode) {
  const std::string config = WriteConfig(1, "queue_frames: 8");
  auto participant = Join();
  ASSERT_TRUE(participant.ok()) << participant.status().ToString();
  auto reader = transport::Reader<transport::WindowMsg>::Create(
      *participant, transport::kLiveWindowTopic, transport::QosClass::kWork, kRunId);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();

  CommandResult r;
  // ctest runs the tests with COLON3R_LOG_LEVEL=warn; the per-window lines checked below are info.
  std::thread ingest([&] {
    r = RunCommand("COLON3R_LOG_LEVEL=info " + IngestBinary() + " --config " + config, true);
  });
  const Received got = Read(*reader, [](const Received&) { return false; });
  ingest.join();
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ASSERT_TRUE(got.end.has_value()) << "no end-of-stream marker\n" << r.output;
  EXPECT_EQ(got.end->update, kFrames) << "frames captured";
  EXPECT_GE(got.end->start, 0) << "frames dropped";
  EXPECT_TRUE(got.end->tensors.empty());
  EXPECT_EQ(got.end->sequence, "invivo");
  // Every frame captured was either windowed or dropped; without drops that makes 7 windows.
  if (got.end->start == 0) {
    EXPECT_EQ(got.end->window_index, 1 + (kFrames - kWindowFrames) / kStride);
  }
  ASSERT_FALSE(got.windows.empty()) << r.output;
  EXPECT_LE(static_cast<int64_t>(got.windows.size()), got.end->window_index);
  std::vector<int64_t> previous;
  int64_t previous_index = -1;
  for (const transport::WindowMsg& w : got.windows) {
    EXPECT_GT(w.window_index, previous_index);
    const std::vector<int64_t> ids = CheckWindow(w);
    // Consecutive windows share window_frames - stride frames.
    if (w.window_index == previous_index + 1 && !previous.empty() && !ids.empty()) {
      EXPECT_EQ(std::vector<int64_t>(previous.begin() + kStride, previous.end()),
                std::vector<int64_t>(ids.begin(), ids.begin() + (kWindowFrames - kStride)))
          << "window " << w.window_index;
    }
    previous = ids;
    previous_index = w.window_index;
  }
  EXPECT_THAT(r.output, HasSubstr("live window=0 frames=0..3"));
  EXPECT_THAT(r.output, HasSubstr("capture_to_publish_ms="));
  EXPECT_THAT(r.output, HasSubstr("live end of stream"));
}

TEST_F(LiveIngestTest, SigtermStopsALoopingSourceWithAnEndMarker) {
  const std::string config = WriteConfig(2, "queue_frames: 2 loop: true");
  auto participant = Join();
  ASSERT_TRUE(participant.ok()) << participant.status().ToString();
  auto reader = transport::Reader<transport::WindowMsg>::Create(
      *participant, transport::kLiveWindowTopic, transport::QosClass::kWork, kRunId);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  const std::string log = dir_.File("ingest.log");
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const std::string cmd = "export COLON3R_LOG_LEVEL=info; exec " + IngestBinary() +
                            " --config " + config + " > " + log + " 2>&1";
    execl("/bin/sh", "sh", "-c", cmd.c_str(), nullptr);
    _exit(127);
  }
  // The looping ingest never ends by itself: SIGKILL it if the test leaves before its SIGTERM.
  struct KillOnExit {
    pid_t pid;
    ~KillOnExit() {
      if (pid > 0 && waitpid(pid, nullptr, WNOHANG) == 0) {
        kill(pid, SIGKILL);
        waitpid(pid, nullptr, 0);
      }
    }
  } guard{pid};
  // More windows than one pass holds: the loop is running.
  Received got = Read(*reader, [](const Received& g) { return g.windows.size() >= 10; });
  const bool looping = got.windows.size() >= 10;
  ASSERT_EQ(kill(pid, SIGTERM), 0);
  const Received rest = Read(*reader, [](const Received&) { return false; });
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  guard.pid = 0;
  EXPECT_TRUE(looping) << ReadFile(log);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << ReadFile(log);
  ASSERT_TRUE(rest.end.has_value() || got.end.has_value()) << ReadFile(log);
  const transport::WindowMsg& end = rest.end ? *rest.end : *got.end;
  EXPECT_GE(end.window_index, 10);
  EXPECT_GT(end.update, kFrames);
  EXPECT_THAT(ReadFile(log), HasSubstr("stopped (signal)"));
}

}  // namespace
}  // namespace colon3r
