#include "colon3r/data/video.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "colon3r/data/image_io.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "io_fixtures.hpp"

namespace colon3r::data {
namespace {

namespace fs = std::filesystem;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::HasSubstr;
using testing::MakeSequence;
using testing::MaxAbsDiff;
using testing::MaxPoseDiff;

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// A smooth image (MJPG is lossy; smooth content survives it well).
cv::Mat Smooth(int w, int h, int f) {
  cv::Mat rgb(h, w, CV_8UC3);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      rgb.at<cv::Vec3b>(v, u) = cv::Vec3b(static_cast<uchar>(60 + 4 * u + 10 * f),
                                          static_cast<uchar>(50 + 5 * v), static_cast<uchar>(120));
    }
  }
  return rgb;
}

TEST(Video, MjpgAviRoundTripWithGroundTruthFolder) {
  TempDir tmp;
  Sequence seq = MakeSequence(4, testing::SmallScaramuzza(32, 0.75));
  for (size_t i = 0; i < seq.size(); ++i) seq.rgb[i] = Smooth(32, 24, static_cast<int>(i));
  ASSERT_OK(WriteVideo(seq, tmp.File("out")));
  EXPECT_TRUE(fs::exists(tmp.File("out/video.avi")));
  EXPECT_TRUE(fs::exists(tmp.File("out/gt/0003_depth.tiff")));
  EXPECT_TRUE(fs::exists(tmp.File("out/gt/pose.txt")));
  EXPECT_FALSE(fs::exists(tmp.File("out/gt/0000_color.png")));
  ASSERT_OK_AND_ASSIGN(const int64_t count, CountVideoFrames(tmp.File("out")));
  EXPECT_EQ(count, 4);
  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadVideo(tmp.File("out")));
  ASSERT_EQ(back.size(), 4u);
  EXPECT_EQ(back.name, "out");
  ASSERT_EQ(back.timestamps_s.size(), 4u);
  EXPECT_NEAR(back.timestamps_s[3], 0.1, 1e-9);  // 30 fps
  ASSERT_EQ(back.depth_cm.size(), 4u);
  ASSERT_EQ(back.world_to_camera.size(), 4u);
  EXPECT_EQ(back.camera.model, CameraSpec::Model::kScaramuzza);
  EXPECT_DOUBLE_EQ(back.camera.scaramuzza.a3, seq.camera.scaramuzza.a3);
  for (size_t i = 0; i < 4; ++i) {
    cv::Mat diff;
    cv::absdiff(back.rgb[i], seq.rgb[i], diff);
    EXPECT_LT(cv::mean(diff)[0], 6.0) << "frame " << i;  // lossy JPEG
    EXPECT_LE(MaxAbsDiff(back.depth_cm[i], seq.depth_cm[i]), 10.0 / 65535 + 1e-6);
    EXPECT_LE(MaxPoseDiff(back.world_to_camera[i], seq.world_to_camera[i]), 1e-8);
  }
  // A range reads the matching video frames and ground truth.
  VideoReadOptions options;
  options.range = {2, 2};
  ASSERT_OK_AND_ASSIGN(const Sequence part, ReadVideo(tmp.File("out/video.avi"), options));
  ASSERT_EQ(part.size(), 2u);
  EXPECT_LE(MaxPoseDiff(part.world_to_camera[0], seq.world_to_camera[2]), 1e-8);
  cv::Mat diff;
  cv::absdiff(part.rgb[1], seq.rgb[3], diff);
  EXPECT_LT(cv::mean(diff)[0], 6.0);
  EXPECT_NEAR(part.timestamps_s[0], 2.0 / 30.0, 1e-9);
}

TEST(Video, VideoWithoutCalibrationHasAnUnknownCamera) {
  TempDir tmp;
  Sequence seq;
  seq.rgb = {Smooth(32, 24, 0), Smooth(32, 24, 1)};
  ASSERT_OK(WriteVideo(seq, tmp.path()));
  EXPECT_FALSE(fs::exists(tmp.File("gt")));
  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadVideo(tmp.path()));
  EXPECT_EQ(back.size(), 2u);
  EXPECT_FALSE(back.has_depth());
  EXPECT_EQ(back.camera.width, 32);
  EXPECT_EQ(back.camera.height, 24);
  EXPECT_EQ(back.camera.fx, 0.0);
}

TEST(Video, ImageFolderIsReadInNaturalOrder) {
  TempDir tmp;
  for (int k : {10, 2, 1}) {
    cv::Mat bgr(12, 16, CV_8UC3, cv::Scalar(k, 2 * k, 3 * k));  // B, G, R
    ASSERT_OK(WriteImage(tmp.File("frame_" + std::to_string(k) + ".png"), bgr));
  }
  std::ofstream(tmp.File("notes.txt")) << "not an image";
  ASSERT_OK_AND_ASSIGN(const auto files, ListImageFiles(tmp.path()));
  ASSERT_EQ(files.size(), 3u);
  EXPECT_EQ(fs::path(files[2]).filename(), "frame_10.png");
  ASSERT_OK_AND_ASSIGN(const Sequence seq, ReadVideo(tmp.path()));
  ASSERT_EQ(seq.size(), 3u);
  EXPECT_EQ(seq.rgb[1].at<cv::Vec3b>(0, 0), cv::Vec3b(6, 4, 2));  // RGB order
  EXPECT_EQ(seq.rgb[2].at<cv::Vec3b>(0, 0), cv::Vec3b(30, 20, 10));
  EXPECT_TRUE(seq.timestamps_s.empty());
}

TEST(Video, CorruptFilesFailNamingThem) {
  TempDir tmp;
  std::ofstream(tmp.File("broken.avi")) << "RIFF\x10\0\0\0AVI garbage";
  EXPECT_THAT(ReadVideo(tmp.File("broken.avi")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("broken.avi")));
  fs::create_directories(tmp.File("images"));
  ASSERT_OK(WriteImage(tmp.File("images/0.png"), cv::Mat(4, 4, CV_8UC3, cv::Scalar::all(9))));
  std::ofstream(tmp.File("images/1.png")) << "\x89PNG\r\n\x1a\n truncated";
  EXPECT_THAT(ReadVideo(tmp.File("images")), StatusIs(StatusCode::kDataLoss, HasSubstr("1.png")));
  EXPECT_THAT(ReadVideo(tmp.File("missing")),
              StatusIs(StatusCode::kNotFound, HasSubstr("missing")));
}

TEST(Video, MjpgAviIsWrittenNativelyAndDeterministically) {
  TempDir tmp;
  Sequence seq;
  for (int f = 0; f < 3; ++f) seq.rgb.push_back(Smooth(32, 24, f));
  ASSERT_OK(WriteVideo(seq, tmp.File("a")));
  ASSERT_OK(WriteVideo(seq, tmp.File("b")));
  const std::string a = ReadBytes(tmp.File("a/video.avi"));
  EXPECT_EQ(a.substr(0, 4), "RIFF");
  EXPECT_EQ(a.substr(8, 4), "AVI ");
  EXPECT_NE(a.find("vidsMJPG"), std::string::npos);
  EXPECT_EQ(a, ReadBytes(tmp.File("b/video.avi")));
  // No temporary file is left behind.
  int entries = 0;
  for (const auto& entry : fs::directory_iterator(tmp.File("a"))) {
    ++entries;
    EXPECT_EQ(entry.path().filename(), "video.avi");
  }
  EXPECT_EQ(entries, 1);
}

TEST(Video, RangeReadDoesNotDecodeSkippedFrames) {
  TempDir tmp;
  Sequence seq;
  for (int f = 0; f < 4; ++f) seq.rgb.push_back(Smooth(32, 24, f));
  ASSERT_OK(WriteVideo(seq, tmp.path()));
  // Break the JPEG of frame 0 (its first chunk), keeping the container intact.
  std::string bytes = ReadBytes(tmp.File("video.avi"));
  const size_t first = bytes.find("00dc");
  ASSERT_NE(first, std::string::npos);
  bytes[first + 8] = 'X';
  std::ofstream(tmp.File("video.avi"), std::ios::binary | std::ios::trunc) << bytes;
  VideoReadOptions options;
  options.range = {1, -1};
  ASSERT_OK_AND_ASSIGN(const Sequence part, ReadVideo(tmp.path(), options));
  ASSERT_EQ(part.size(), 3u);
  cv::Mat diff;
  cv::absdiff(part.rgb[0], seq.rgb[1], diff);
  EXPECT_LT(cv::mean(diff)[0], 6.0);
  EXPECT_THAT(ReadVideo(tmp.path()),
              StatusIs(StatusCode::kDataLoss,
                       ::testing::AllOf(HasSubstr("video.avi"), HasSubstr("frame 0"))));
  ASSERT_OK_AND_ASSIGN(const int64_t count, CountVideoFrames(tmp.path()));
  EXPECT_EQ(count, 4);  // from the index
  options.range = {4, -1};
  EXPECT_THAT(ReadVideo(tmp.path(), options),
              StatusIs(StatusCode::kOutOfRange, HasSubstr("start frame 4")));
}

TEST(Video, OtherContainersGoThroughVideoio) {
#if !COLON3R_HAVE_VIDEOIO
  GTEST_SKIP() << "this build has no OpenCV videoio";
#else
  TempDir tmp;
  Sequence seq;
  for (int f = 0; f < 3; ++f) seq.rgb.push_back(Smooth(32, 24, f));
  VideoWriteOptions options;
  options.file_name = "clip.mkv";
  const Status written = WriteVideo(seq, tmp.path(), options);
  if (written.code() == StatusCode::kUnavailable) {
    GTEST_SKIP() << "no OpenCV backend writes MJPG to .mkv: " << written;
  }
  ASSERT_OK(written);
  ASSERT_OK_AND_ASSIGN(const int64_t count, CountVideoFrames(tmp.File("clip.mkv")));
  EXPECT_EQ(count, 3);
  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadVideo(tmp.path()));
  ASSERT_EQ(back.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    cv::Mat diff;
    cv::absdiff(back.rgb[i], seq.rgb[i], diff);
    EXPECT_LT(cv::mean(diff)[0], 6.0) << "frame " << i;
  }
#endif
}

TEST(Video, WithoutVideoioOnlyMjpgAviIsSupported) {
#if COLON3R_HAVE_VIDEOIO
  GTEST_SKIP() << "this build has OpenCV videoio";
#else
  TempDir tmp;
  Sequence seq;
  for (int f = 0; f < 2; ++f) seq.rgb.push_back(Smooth(32, 24, f));
  VideoWriteOptions options;
  options.fourcc = "XVID";
  EXPECT_THAT(
      WriteVideo(seq, tmp.File("xvid"), options),
      StatusIs(StatusCode::kUnavailable,
               ::testing::AllOf(HasSubstr("video.avi"), HasSubstr("videoio"), HasSubstr("MJPG"))));
  EXPECT_FALSE(fs::exists(tmp.File("xvid/video.avi")));
  options.fourcc = "MJPG";
  options.file_name = "clip.mp4";
  EXPECT_THAT(WriteVideo(seq, tmp.File("mp4"), options),
              StatusIs(StatusCode::kUnavailable, HasSubstr("clip.mp4")));
  std::ofstream(tmp.File("clip.mp4"), std::ios::binary) << std::string(
      "\0\0\0\x18"
      "ftypmp42\0\0\0\0mp42isom",
      24);
  EXPECT_THAT(ReadVideo(tmp.File("clip.mp4")),
              StatusIs(StatusCode::kFailedPrecondition,
                       ::testing::AllOf(HasSubstr("clip.mp4"), HasSubstr("videoio"),
                                        HasSubstr("image folder"))));
  EXPECT_THAT(CountVideoFrames(tmp.File("clip.mp4")),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("clip.mp4")));
#endif
}

}  // namespace
}  // namespace colon3r::data
