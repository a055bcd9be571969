#include "colon3r/data/video.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <fstream>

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
    cv::imwrite(tmp.File("frame_" + std::to_string(k) + ".png"), bgr);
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
  cv::imwrite(tmp.File("images/0.png"), cv::Mat(4, 4, CV_8UC3, cv::Scalar::all(9)));
  std::ofstream(tmp.File("images/1.png")) << "\x89PNG\r\n\x1a\n truncated";
  EXPECT_THAT(ReadVideo(tmp.File("images")), StatusIs(StatusCode::kDataLoss, HasSubstr("1.png")));
  EXPECT_THAT(ReadVideo(tmp.File("missing")),
              StatusIs(StatusCode::kNotFound, HasSubstr("missing")));
}

}  // namespace
}  // namespace colon3r::data
