// The live path of colon3r::data: the bounded drop-oldest FrameQueue, the capture thread that never
// waits for its consumer, the three sources, and the windower. Real files (a simulated video
// written as MJPG AVI, images written by another thread), real threads; no timing assertion
// beyond lower bounds, and a watchdog that fails a test that would otherwise hang.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <unistd.h>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <thread>

#include "colon3r/core/file_util.hpp"
#include "colon3r/data/frame_queue.hpp"
#include "colon3r/data/image_io.hpp"
#include "colon3r/data/live_capture.hpp"
#include "colon3r/data/live_source.hpp"
#include "colon3r/data/live_windower.hpp"
#include "colon3r/data/simulator.hpp"
#include "colon3r/data/video.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::data {
namespace {

namespace fs = std::filesystem;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::HasSubstr;
using Clock = std::chrono::steady_clock;

constexpr int kVideoFrames = 12;
constexpr double kVideoFps = 20;

// Aborts the test binary (a failure for ctest) when the scope is still running after `limit`:
// a deadlock fails instead of hanging CI.
class Watchdog {
 public:
  Watchdog(const char* what, std::chrono::seconds limit) : what_(what) {
    thread_ = std::thread([this, limit] {
      std::unique_lock<std::mutex> lock(mutex_);
      if (!done_cv_.wait_for(lock, limit, [this] { return done_; })) {
        std::fprintf(stderr, "watchdog: %s did not finish within %lld s (deadlock?)\n", what_,
                     static_cast<long long>(limit.count()));
        std::abort();
      }
    });
  }
  ~Watchdog() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
    }
    done_cv_.notify_all();
    thread_.join();
  }

 private:
  const char* what_;
  std::mutex mutex_;
  std::condition_variable done_cv_;
  bool done_ = false;
  std::thread thread_;
};

LiveFrame Frame(int64_t id, int value = 0, int width = 28, int height = 21) {
  LiveFrame f;
  f.frame_id = id;
  f.timestamp_s = 0.1 * static_cast<double>(id);
  f.capture_ns = 1000 + id;
  f.rgb = cv::Mat(height, width, CV_8UC3, cv::Scalar(value, 255 - value, (3 * value) % 256));
  return f;
}

// A simulated in-vivo sequence written as <dir>/video.avi (MJPG) at kVideoFps, once per binary.
class LiveVideoTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(fs::temp_directory_path() /
                           ("colon3r-live-video-" + std::to_string(::getpid())));
    (void)RemoveTree(*dir_);
    fs::create_directories(*dir_);
    auto options = LoadSimulatorPreset("invivo");
    ASSERT_TRUE(options.ok()) << options.status().ToString();
    auto simulator = ColonSimulator::Create(*options, 7);
    ASSERT_TRUE(simulator.ok()) << simulator.status().ToString();
    auto seq = simulator->Render(kVideoFrames, 64, 48);
    ASSERT_TRUE(seq.ok()) << seq.status().ToString();
    VideoWriteOptions write;
    write.fps = kVideoFps;
    write.write_ground_truth = false;
    ASSERT_OK(WriteVideo(*seq, File("endo"), write));
    auto decoded = ReadVideo(File("endo"));
    ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
    frames_ = new std::vector<cv::Mat>(decoded->rgb);
  }
  static void TearDownTestSuite() {
    delete frames_;
    (void)RemoveTree(*dir_);
    delete dir_;
  }
  static std::string File(const std::string& name) { return (fs::path(*dir_) / name).string(); }
  static std::string Video() { return File("endo/video.avi"); }

  static std::string* dir_;
  static std::vector<cv::Mat>* frames_;  // the decoded frames of the file, RGB
};
std::string* LiveVideoTest::dir_ = nullptr;
std::vector<cv::Mat>* LiveVideoTest::frames_ = nullptr;

bool SameImage(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

std::vector<LiveFrame> Drain(LiveSource& source) {
  std::vector<LiveFrame> frames;
  while (true) {
    auto next = source.Next();
    EXPECT_TRUE(next.ok()) << next.status().ToString();
    if (!next.ok() || !next->has_value()) break;
    frames.push_back(std::move(**next));
  }
  return frames;
}

TEST(FrameQueue, DropsTheOldestFramesWhenFullAndKeepsTheSurvivorsInOrder) {
  FrameQueue queue(4);
  for (int64_t id = 0; id < 10; ++id) EXPECT_TRUE(queue.Push(Frame(id)));
  const FrameQueue::Stats s = queue.stats();
  EXPECT_EQ(s.pushed, 10);
  EXPECT_EQ(s.dropped, 6);
  EXPECT_EQ(s.popped, 0);
  EXPECT_EQ(s.depth, 4u);
  for (int64_t id = 6; id < 10; ++id) {
    auto f = queue.Pop(std::chrono::milliseconds(0));
    ASSERT_TRUE(f.has_value());
    EXPECT_EQ(f->frame_id, id);
  }
  EXPECT_FALSE(queue.Pop(std::chrono::milliseconds(1)).has_value());  // empty: a timeout
  EXPECT_FALSE(queue.drained());
  EXPECT_EQ(queue.popped(), 4);
  EXPECT_EQ(queue.pushed(), queue.popped() + queue.dropped() + static_cast<int64_t>(queue.size()));
}

TEST(FrameQueue, CloseRefusesPushesDrainsWhatIsQueuedAndWakesAWaitingConsumer) {
  Watchdog watchdog("FrameQueue::Pop after Close", std::chrono::seconds(30));
  FrameQueue queue(3);
  ASSERT_TRUE(queue.Push(Frame(0)));
  ASSERT_TRUE(queue.Push(Frame(1)));
  queue.Close();
  EXPECT_FALSE(queue.Push(Frame(2)));
  EXPECT_EQ(queue.pushed(), 2);
  EXPECT_EQ(queue.Pop(std::chrono::hours(1))->frame_id, 0);
  EXPECT_EQ(queue.Pop(std::chrono::hours(1))->frame_id, 1);
  EXPECT_TRUE(queue.drained());
  EXPECT_FALSE(queue.Pop(std::chrono::hours(1)).has_value());  // at once, not after an hour

  FrameQueue waiting(2);
  std::atomic<bool> woke{false};
  std::thread consumer([&] {
    EXPECT_FALSE(waiting.Pop(std::chrono::hours(1)).has_value());
    woke = true;
  });
  waiting.Close();
  consumer.join();
  EXPECT_TRUE(woke);
}

TEST_F(LiveVideoTest, VideoFilePlaysEveryFrameInOrderAtTheFilesRateInRealTime) {
  const auto t0 = Clock::now();
  ASSERT_OK_AND_ASSIGN(auto source, LiveSource::Open("video_file", Video(), {}));
  EXPECT_EQ(source->name(), "endo");
  EXPECT_DOUBLE_EQ(source->fps(), kVideoFps);
  const std::vector<LiveFrame> frames = Drain(*source);
  const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
  ASSERT_EQ(frames.size(), static_cast<size_t>(kVideoFrames));
  int64_t previous_ns = 0;
  for (int k = 0; k < kVideoFrames; ++k) {
    EXPECT_EQ(frames[k].frame_id, k);
    EXPECT_NEAR(frames[k].timestamp_s, k / kVideoFps, 1e-12);
    EXPECT_TRUE(SameImage(frames[k].rgb, (*frames_)[k])) << "frame " << k;
    EXPECT_GE(frames[k].capture_ns, previous_ns);
    previous_ns = frames[k].capture_ns;
  }
  // Paced on the file's clock: a lower bound only (a loaded machine may be slower, never faster).
  EXPECT_GE(elapsed, (kVideoFrames - 1) / kVideoFps);
  EXPECT_EQ(source->frames(), kVideoFrames);
}

TEST_F(LiveVideoTest, VideoFileLoopsRestartingIdsUpToMaxFramesAtTheConfiguredRate) {
  LiveSourceOptions options;
  options.fps = 500;
  options.loop = true;
  options.max_frames = 2 * kVideoFrames + 5;
  ASSERT_OK_AND_ASSIGN(auto source, LiveSource::Open("video_file", File("endo"), options));
  const std::vector<LiveFrame> frames = Drain(*source);
  ASSERT_EQ(frames.size(), static_cast<size_t>(options.max_frames));
  for (size_t i = 0; i < frames.size(); ++i) {
    const int64_t k = static_cast<int64_t>(i) % kVideoFrames;  // a new pass restarts the ids
    EXPECT_EQ(frames[i].frame_id, k);
    EXPECT_NEAR(frames[i].timestamp_s, static_cast<double>(k) / 500.0, 1e-12);
    EXPECT_TRUE(SameImage(frames[i].rgb, (*frames_)[k])) << "frame " << i;
  }
}

TEST_F(LiveVideoTest, CaptureThreadFasterThanItsConsumerNeverBlocksAndDropsTheOldest) {
  Watchdog watchdog("LiveCapture with a sleeping consumer", std::chrono::seconds(30));
  LiveSourceOptions options;
  options.fps = 1000;
  options.loop = true;
  options.max_frames = 60;
  ASSERT_OK_AND_ASSIGN(auto source, LiveSource::Open("video_file", Video(), options));
  FrameQueue queue(8);
  LiveCapture capture(std::move(source), &queue);
  // The consumer sleeps until the producer has finished every frame: it never waited for us.
  while (!capture.finished()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  EXPECT_EQ(capture.stats().frames, 60);
  EXPECT_EQ(capture.stats().errors, 0);
  EXPECT_OK(capture.status());
  EXPECT_EQ(queue.pushed(), 60);
  EXPECT_EQ(queue.dropped(), 60 - 8);
  EXPECT_TRUE(queue.closed());
  // The survivors are the newest frames, oldest first (frame n of the looped file has id n % 12).
  for (int64_t n = 60 - 8; n < 60; ++n) {
    auto f = queue.Pop(std::chrono::seconds(1));
    ASSERT_TRUE(f.has_value());
    EXPECT_EQ(f->frame_id, n % kVideoFrames);
    EXPECT_TRUE(SameImage(f->rgb, (*frames_)[n % kVideoFrames])) << "frame " << n;
  }
  EXPECT_TRUE(queue.drained());
  EXPECT_EQ(queue.pushed(), queue.popped() + queue.dropped());
}

TEST_F(LiveVideoTest, StopReturnsWithAStalledOrAbsentConsumer) {
  Watchdog watchdog("LiveCapture::Stop", std::chrono::seconds(30));
  {
    // A stalled consumer: it took one frame and never comes back; the video loops forever.
    LiveSourceOptions options;
    options.loop = true;
    ASSERT_OK_AND_ASSIGN(auto source, LiveSource::Open("video_file", Video(), options));
    FrameQueue queue(2);
    LiveCapture capture(std::move(source), &queue);
    ASSERT_TRUE(queue.Pop(std::chrono::seconds(20)).has_value());
    while (queue.dropped() == 0) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    capture.Stop();
    EXPECT_TRUE(capture.finished());
    EXPECT_TRUE(queue.closed());
    EXPECT_GE(capture.stats().frames, 4);
  }
  {
    // No consumer at all, and a source waiting 100 s for its next frame: Stop interrupts it.
    LiveSourceOptions options;
    options.fps = 0.01;
    ASSERT_OK_AND_ASSIGN(auto source, LiveSource::Open("video_file", Video(), options));
    FrameQueue queue(2);
    LiveCapture capture(std::move(source), &queue);
    while (queue.pushed() < 1) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    capture.Stop();
    EXPECT_TRUE(capture.finished());
    EXPECT_EQ(capture.stats().frames, 1);
  }
  {
    // The consumer went away and closed the queue: the capture thread ends by itself.
    LiveSourceOptions options;
    options.fps = 200;
    options.loop = true;
    ASSERT_OK_AND_ASSIGN(auto source, LiveSource::Open("video_file", Video(), options));
    FrameQueue queue(2);
    LiveCapture capture(std::move(source), &queue);
    queue.Close();
    while (!capture.finished()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }  // destructor: Stop() on a finished thread
}

TEST(LiveImageFolder, TakesFilesWrittenWhileItRunsInNameOrderAndEndsAfterTheIdleTimeout) {
  Watchdog watchdog("image_folder source", std::chrono::seconds(60));
  TempDir dir;
  // Present before the source opens, named out of order.
  for (int k : {10, 2, 1})
    ASSERT_OK(WriteImage(dir.File(std::to_string(k) + ".png"), Frame(0, k).rgb));
  ASSERT_OK(WriteImage(dir.File(".hidden.png"), Frame(0, 99).rgb));  // hidden: ignored
  LiveSourceOptions options;
  options.fps = 50;  // polls per second
  options.idle_timeout_s = 3;
  ASSERT_OK_AND_ASSIGN(auto source, LiveSource::Open("image_folder", dir.path(), options));
  EXPECT_EQ(source->name(), fs::path(dir.path()).filename().string());

  std::atomic<int> written{0};
  std::mutex m;
  std::condition_variable cv;
  int taken = 0;
  // Each new file is written (temporary name + rename) after the previous one was taken.
  std::thread writer([&] {
    for (int k = 11; k <= 13; ++k) {
      std::unique_lock<std::mutex> lock(m);
      cv.wait(lock, [&] { return taken >= k - 8; });
      lock.unlock();
      EXPECT_OK(WriteImage(dir.File(std::to_string(k) + ".png"), Frame(0, k).rgb));
      ++written;
    }
  });
  std::vector<LiveFrame> frames;
  Clock::time_point last_taken{};
  while (true) {
    auto next = source->Next();
    ASSERT_TRUE(next.ok()) << next.status().ToString();
    if (!next->has_value()) break;
    last_taken = Clock::now();
    frames.push_back(std::move(**next));
    {
      std::lock_guard<std::mutex> lock(m);
      taken = static_cast<int>(frames.size());
    }
    cv.notify_all();
  }
  const double idle = std::chrono::duration<double>(Clock::now() - last_taken).count();
  writer.join();
  ASSERT_EQ(frames.size(), 6u);
  const std::vector<int> expected = {1, 2, 10, 11, 12, 13};
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(frames[i].frame_id, static_cast<int64_t>(i));
    // WriteImage takes OpenCV's BGR order; the source returns RGB.
    cv::Mat rgb;
    cv::cvtColor(Frame(0, expected[i]).rgb, rgb, cv::COLOR_BGR2RGB);
    EXPECT_TRUE(SameImage(frames[i].rgb, rgb)) << "frame " << i;
    if (i > 0) {
      EXPECT_GE(frames[i].timestamp_s, frames[i - 1].timestamp_s);
    }
  }
  // The source's idle clock starts at its last activity (the poll that first saw the last file,
  // a poll or more before Next() returned it), the test's when Next() returned: the stream must
  // not end early, so a lower bound with slack for a loaded machine's scheduling.
  EXPECT_GE(idle, options.idle_timeout_s - 0.5);
}

TEST(LiveImageFolder, MissingFolderIsNotFoundNamingTheField) {
  EXPECT_THAT(LiveSource::Open("image_folder", "/nonexistent/live", {}).status(),
              StatusIs(StatusCode::kNotFound, HasSubstr("pipeline.live.uri")));
}

TEST(LiveSource, UnknownKindAndBadOptionsNameTheirField) {
  EXPECT_THAT(LiveSource::Open("webcam", "0", {}).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("pipeline.live.kind")));
  LiveSourceOptions options;
  options.idle_timeout_s = 0;
  EXPECT_THAT(LiveSource::Open("image_folder", "/tmp", options).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("pipeline.live.idle_timeout_s")));
}

TEST_F(LiveVideoTest, CaptureNeedsVideoio) {
#if COLON3R_HAVE_VIDEOIO
  // videoio opens a file name like a stream URL.
  auto source = LiveSource::Open("capture", Video(), {});
  if (!source.ok())
    GTEST_SKIP() << "no videoio backend reads AVI here: " << source.status().ToString();
  EXPECT_EQ((*source)->name(), "capture:" + Video());
  const std::vector<LiveFrame> frames = Drain(**source);
  EXPECT_EQ(frames.size(), static_cast<size_t>(kVideoFrames));
#else
  EXPECT_THAT(LiveSource::Open("capture", "0", {}).status(),
              StatusIs(StatusCode::kFailedPrecondition,
                       ::testing::AllOf(HasSubstr("pipeline.live.kind"), HasSubstr("videoio"))));
#endif
}

TEST(LiveWindower, ConsecutiveWindowsShareFramesAndShowDropGaps) {
  LiveWindowerOptions options;
  options.window_frames = 4;
  options.stride = 2;
  options.prepare.image_size = 28;
  ASSERT_OK_AND_ASSIGN(LiveWindower windower, LiveWindower::Create(options, "live"));
  // Frame 6 was dropped by the queue.
  const std::vector<int64_t> ids = {0, 1, 2, 3, 4, 5, 7, 8, 9};
  std::vector<LiveWindow> windows;
  for (int64_t id : ids) {
    LiveFrame f = Frame(id, static_cast<int>(20 * id), 56, 42);
    ASSERT_OK_AND_ASSIGN(std::optional<LiveWindow> w, windower.Add(f));
    if (w) windows.push_back(std::move(*w));
  }
  ASSERT_EQ(windows.size(), 3u);
  const std::vector<std::vector<int64_t>> expected = {{0, 1, 2, 3}, {2, 3, 4, 5}, {4, 5, 7, 8}};
  for (size_t i = 0; i < windows.size(); ++i) {
    const LiveWindow& w = windows[i];
    EXPECT_EQ(w.index, static_cast<int64_t>(i));
    EXPECT_EQ(w.frame_ids, expected[i]);
    EXPECT_EQ(w.tensors.start, expected[i][0]);
    EXPECT_EQ(w.tensors.sequence, "live");
    EXPECT_EQ(w.capture_ns[3], 1000 + expected[i][3]);
    EXPECT_DOUBLE_EQ(w.timestamps_s[0], 0.1 * static_cast<double>(expected[i][0]));
    // Prepared as WindowDataset prepares a window: PrepareWindow of the same frames, bit for bit.
    Sequence seq;
    seq.name = "live";
    seq.camera.width = 56;
    seq.camera.height = 42;
    for (int64_t id : expected[i])
      seq.rgb.push_back(Frame(id, static_cast<int>(20 * id), 56, 42).rgb);
    ASSERT_OK_AND_ASSIGN(const WindowTensors reference, PrepareWindow(seq, options.prepare));
    ASSERT_EQ(w.tensors.images.sizes(), reference.images.sizes());
    EXPECT_EQ(w.tensors.images.sizes(), (at::IntArrayRef{4, 3, 28, 28}));
    EXPECT_TRUE(at::equal(w.tensors.images, reference.images)) << "window " << i;
  }
  EXPECT_EQ(windower.windows(), 3);
  EXPECT_EQ(windower.frames(), static_cast<int64_t>(ids.size()));
}

TEST(LiveWindower, RejectsBadOptionsNamingTheField) {
  LiveWindowerOptions options;
  options.window_frames = 4;
  options.stride = 0;
  EXPECT_THAT(LiveWindower::Create(options, "x").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("map.stride")));
  options.stride = 5;
  EXPECT_THAT(LiveWindower::Create(options, "x").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("map.stride")));
  options.stride = 4;
  options.prepare.image_size = 30;
  EXPECT_THAT(LiveWindower::Create(options, "x").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("model.image_size")));
  options.prepare.image_size = 28;
  ASSERT_OK_AND_ASSIGN(LiveWindower windower, LiveWindower::Create(options, "x"));
  LiveFrame grey = Frame(0);
  grey.rgb = cv::Mat(21, 28, CV_8UC1, cv::Scalar(3));
  EXPECT_THAT(windower.Add(grey).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("live frame 0")));
}

TEST(LiveWindower, FrameIdsGoingBackStartANewPass) {
  LiveWindowerOptions options;
  options.window_frames = 3;
  options.stride = 3;
  options.prepare.image_size = 28;
  ASSERT_OK_AND_ASSIGN(LiveWindower windower, LiveWindower::Create(options, "x"));
  std::vector<std::vector<int64_t>> windows;
  for (int64_t id : {0, 1, 2, 3, 4, 0, 1, 2}) {  // a looped file: the second pass starts at 0
    ASSERT_OK_AND_ASSIGN(std::optional<LiveWindow> w, windower.Add(Frame(id, 1, 56, 42)));
    if (w) windows.push_back(w->frame_ids);
  }
  EXPECT_EQ(windows, (std::vector<std::vector<int64_t>>{{0, 1, 2}, {0, 1, 2}}));
  EXPECT_EQ(windower.discarded(), 2);  // frames 3 and 4 of the first pass
}

TEST(LiveWindower, ASizeChangeRestartsTheWindow) {
  LiveWindowerOptions options;
  options.window_frames = 2;
  options.stride = 1;
  options.prepare.image_size = 28;
  ASSERT_OK_AND_ASSIGN(LiveWindower windower, LiveWindower::Create(options, "x"));
  ASSERT_OK(windower.Add(Frame(0, 1, 84, 28)).status());  // prepared to 28x14
  ASSERT_OK_AND_ASSIGN(std::optional<LiveWindow> w, windower.Add(Frame(1, 1, 56, 42)));  // 28x28
  EXPECT_FALSE(w.has_value());
  EXPECT_EQ(windower.discarded(), 1);
  ASSERT_OK_AND_ASSIGN(w, windower.Add(Frame(2, 1, 56, 42)));
  ASSERT_TRUE(w.has_value());
  EXPECT_EQ(w->frame_ids, (std::vector<int64_t>{1, 2}));
}

}  // namespace
}  // namespace colon3r::data
