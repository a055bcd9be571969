#include "colon3r/data/simcol3d.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <Eigen/Geometry>

#include <filesystem>
#include <fstream>

#include "colon3r/data/image_io.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "io_fixtures.hpp"

namespace colon3r::data {
namespace {

// The decoded image, or an empty one when it cannot be read (the test then fails on it).
cv::Mat ReadOrEmpty(const std::string& path) {
  auto image = ReadImage(path);
  return image.ok() ? *image : cv::Mat();
}


namespace fs = std::filesystem;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;
using testing::MakeSequence;
using testing::MaxAbsDiff;
using testing::MaxPoseDiff;

void WriteText(const std::string& path, const std::string& text) {
  fs::create_directories(fs::path(path).parent_path());
  std::ofstream(path) << text;
}

TEST(Simcol3d, RoundTripKeepsGroundTruthWithinQuantisation) {
  TempDir tmp;
  const Sequence seq = MakeSequence(3, testing::SmallPinhole());
  ASSERT_OK(WriteSimcol3d(seq, tmp.File("SyntheticColon_III"), {"O1"}));
  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadSimcol3d(tmp.File("SyntheticColon_III/Frames_O1")));
  EXPECT_EQ(back.name, "SyntheticColon_III/O1");
  ASSERT_EQ(back.size(), 3u);
  ASSERT_EQ(back.depth_cm.size(), 3u);
  ASSERT_EQ(back.world_to_camera.size(), 3u);
  EXPECT_TRUE(back.normals.empty());  // SimCol3D has none
  const double half_step = 20.0 / 255.0 / 2.0;
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(MaxAbsDiff(back.rgb[i], seq.rgb[i]), 0) << "frame " << i;
    EXPECT_LE(MaxAbsDiff(back.depth_cm[i], seq.depth_cm[i]), half_step + 1e-5) << "frame " << i;
    EXPECT_EQ(cv::countNonZero(back.valid[i] != seq.valid[i]), 0);
    EXPECT_LE(MaxPoseDiff(back.world_to_camera[i], seq.world_to_camera[i]), 1e-12) << i;
  }
  EXPECT_EQ(back.camera.model, CameraSpec::Model::kPinhole);
  EXPECT_DOUBLE_EQ(back.camera.fx, seq.camera.fx);
  EXPECT_DOUBLE_EQ(back.camera.fy, seq.camera.fy);
  EXPECT_DOUBLE_EQ(back.camera.cx, seq.camera.cx);
  EXPECT_DOUBLE_EQ(back.camera.cy, seq.camera.cy);
  // The scene folder with one trajectory reads the same.
  ASSERT_OK_AND_ASSIGN(const int64_t n, CountSimcol3dFrames(tmp.File("SyntheticColon_III")));
  EXPECT_EQ(n, 3);
}

TEST(Simcol3d, FramesAreSixteenBitRgbaHoldingEightBitDataTimes256) {
  TempDir tmp;
  const Sequence seq = MakeSequence(1, testing::SmallPinhole());
  ASSERT_OK(WriteSimcol3d(seq, tmp.path(), {"T1"}));
  const cv::Mat rgba = ReadOrEmpty(tmp.File("Frames_T1/FrameBuffer_0000.png"));
  ASSERT_EQ(rgba.type(), CV_16UC4);
  const cv::Vec<uint16_t, 4> px = rgba.at<cv::Vec<uint16_t, 4>>(3, 5);  // BGRA
  const cv::Vec3b rgb = seq.rgb[0].at<cv::Vec3b>(3, 5);
  EXPECT_EQ(px[2], rgb[0] * 256);
  EXPECT_EQ(px[1], rgb[1] * 256);
  EXPECT_EQ(px[0], rgb[2] * 256);
  EXPECT_EQ(px[3], 65280);
  const cv::Mat depth = ReadOrEmpty(tmp.File("Frames_T1/Depth_0000.png"));
  ASSERT_EQ(depth.type(), CV_16UC1);
  for (int v = 0; v < depth.rows; ++v) {
    for (int u = 0; u < depth.cols; ++u) ASSERT_EQ(depth.at<uint16_t>(v, u) % 256, 0);
  }
  EXPECT_EQ(depth.at<uint16_t>(1, 2), 0);  // invalid
  EXPECT_TRUE(fs::exists(tmp.File("SavedPosition_T1.txt")));
  EXPECT_TRUE(fs::exists(tmp.File("SavedRotationQuaternion_T1.txt")));
  EXPECT_TRUE(fs::exists(tmp.File("cam.txt")));
}

TEST(Simcol3d, DepthScaleIsOver65280AndSaturationIsInvalid) {
  cv::Mat raw(1, 4, CV_16UC1);
  raw.at<uint16_t>(0) = 32640;  // 127.5 * 256 -> 10 cm
  raw.at<uint16_t>(1) = 65280;
  raw.at<uint16_t>(2) = 0;
  raw.at<uint16_t>(3) = 256;
  const cv::Mat cm = DecodeSimcolDepth(raw);
  EXPECT_NEAR(cm.at<float>(0), 10.0, 1e-6);
  EXPECT_EQ(cm.at<float>(1), 0.0f);
  EXPECT_EQ(cm.at<float>(2), 0.0f);
  EXPECT_NEAR(cm.at<float>(3), 20.0 / 255.0, 1e-6);
  cv::Mat far(1, 1, CV_32FC1, cv::Scalar(25.0f));
  EXPECT_EQ(EncodeSimcolDepth(far).at<uint16_t>(0), 65280);
}

TEST(Simcol3d, HandednessConversionIsTheOfficialFlipOfY) {
  // P_rh = S P_lh S, S = diag(1, -1, 1, 1) (anitarau/simcol eval_synthetic_pose.py).
  const Eigen::Vector3d t(-12.696, 3.0, 0.45);
  const Eigen::Quaterniond q =
      Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
  Eigen::Matrix4d p_lh = Eigen::Matrix4d::Identity();
  p_lh.topLeftCorner<3, 3>() = q.toRotationMatrix();
  p_lh.topRightCorner<3, 1>() = t;
  const Eigen::Matrix4d s = Eigen::Vector4d(1, -1, 1, 1).asDiagonal();
  const Eigen::Matrix4d c2w = s * p_lh * s;
  const Eigen::Matrix4d w2c = c2w.inverse();
  const Pose pose = SimcolToWorldToCamera(t, Eigen::Vector4d(q.x(), q.y(), q.z(), q.w()));
  EXPECT_LE((pose - w2c.topRows<3>()).cwiseAbs().maxCoeff(), 1e-12);
  // Equivalent form: flip ty, quaternion (x, y, z, w) -> (-x, y, -z, w).
  const Eigen::Quaterniond flipped(q.w(), -q.x(), q.y(), -q.z());
  EXPECT_LE((c2w.topLeftCorner<3, 3>() - flipped.toRotationMatrix()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_DOUBLE_EQ(c2w(1, 3), -3.0);
  // And back (a non-normalised file quaternion is normalised first).
  const auto [pos, quat] = WorldToCameraToSimcol(pose);
  EXPECT_LE((pos - t).norm(), 1e-12);
  const Pose again = SimcolToWorldToCamera(pos, 2.0 * quat);
  EXPECT_LE(MaxPoseDiff(again, pose), 1e-12);
}

TEST(Simcol3d, ParsesHandWrittenPositionAndQuaternionLines) {
  ASSERT_OK_AND_ASSIGN(
      const auto pos,
      ParseSimcolPositions("-1.269599999999999795e+01 3.000000000000000000e+00 4.5e-01\n"
                           "1 2 3\n",
                           "SavedPosition_T1.txt"));
  ASSERT_EQ(pos.size(), 2u);
  EXPECT_DOUBLE_EQ(pos[0].x(), -12.696);
  EXPECT_DOUBLE_EQ(pos[1].z(), 3.0);
  ASSERT_OK_AND_ASSIGN(const auto quat, ParseSimcolQuaternions("0 0 0 1\n", "q.txt"));
  EXPECT_DOUBLE_EQ(quat[0].w(), 1.0);
  const Pose identity = SimcolToWorldToCamera(pos[1], quat[0]);
  // Identity rotation; camera centre (1, -2, 3) after the y flip.
  EXPECT_LE((identity.col(3) - Eigen::Vector3d(-1, 2, -3)).norm(), 1e-12);
}

TEST(Simcol3d, MalformedPoseLinesFailNamingFileAndLine) {
  EXPECT_THAT(ParseSimcolQuaternions("0 0 0 1\n0 0 1\n", "SavedRotationQuaternion_O1.txt"),
              StatusIs(StatusCode::kDataLoss,
                       HasSubstr("SavedRotationQuaternion_O1.txt line 2: expected 4 numbers "
                                 "(qx qy qz qw), got 3")));
  EXPECT_THAT(ParseSimcolPositions("1 2 nan\n", "p.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("p.txt line 1 field 3")));
  EXPECT_THAT(ParseSimcolQuaternions("0 0 0 0\n", "q.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("q.txt line 1: quaternion has zero norm")));
}

TEST(Simcol3d, CamTxtOfTheReleaseIsReadAsPeersDo) {
  ASSERT_OK_AND_ASSIGN(const auto values,
                       ParseSimcolCam("227.60416 0 227.60416 0 237.5 237.5 0 0 1\n", "cam.txt"));
  ASSERT_OK_AND_ASSIGN(const CameraSpec c, SimcolCameraSpec(values, 475, 475, "cam.txt"));
  EXPECT_DOUBLE_EQ(c.fx, 227.60416);
  EXPECT_DOUBLE_EQ(c.fy, 227.60416);
  EXPECT_DOUBLE_EQ(c.cx, 237.5);
  EXPECT_DOUBLE_EQ(c.cy, 237.5);
  // A proper K is taken as written.
  ASSERT_OK_AND_ASSIGN(const auto k, ParseSimcolCam("200 0 230 0 210 240 0 0 1", "cam.txt"));
  ASSERT_OK_AND_ASSIGN(const CameraSpec d, SimcolCameraSpec(k, 475, 475, "cam.txt"));
  EXPECT_DOUBLE_EQ(d.fy, 210);
  EXPECT_DOUBLE_EQ(d.cy, 240);
  EXPECT_THAT(
      ParseSimcolCam("227.6 0 227.6 0 237.5 237.5 0 0\n", "cam.txt"),
      StatusIs(StatusCode::kDataLoss, HasSubstr("cam.txt line 1: expected 9 numbers, got 8")));
  EXPECT_THAT(ParseSimcolCam("1 0 1 0 1 1 0 0 1\n2 0 2 0 2 2 0 0 1\n", "cam.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("cam.txt line 2")));
}

TEST(Simcol3d, SceneWithSeveralTrajectoriesNeedsOneNamed) {
  TempDir tmp;
  const Sequence seq = MakeSequence(2, testing::SmallPinhole(16, 12));
  ASSERT_OK(WriteSimcol3d(seq, tmp.path(), {"O1"}));
  ASSERT_OK(WriteSimcol3d(MakeSequence(3, testing::SmallPinhole(16, 12)), tmp.path(), {"O2"}));
  EXPECT_THAT(ReadSimcol3d(tmp.path()),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("several trajectories")));
  Simcol3dReadOptions options;
  options.trajectory = "O2";
  ASSERT_OK_AND_ASSIGN(const Sequence o2, ReadSimcol3d(tmp.path(), options));
  EXPECT_EQ(o2.size(), 3u);
}

TEST(Simcol3d, TruncatedFilesFailNamingThem) {
  TempDir tmp;
  ASSERT_OK(WriteSimcol3d(MakeSequence(3, testing::SmallPinhole(16, 12)), tmp.path(), {"T1"}));
  WriteText(tmp.File("SavedPosition_T1.txt"), "1 2 3\n4 5 6\n");
  EXPECT_THAT(ReadSimcol3d(tmp.path()),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("SavedRotationQuaternion_T1.txt: has 3 lines"),
                             HasSubstr("SavedPosition_T1.txt has 2"))));
  ASSERT_OK(WriteSimcol3d(MakeSequence(3, testing::SmallPinhole(16, 12)), tmp.path(), {"T1"}));
  WriteText(tmp.File("Frames_T1/Depth_0002.png"), "\x89PNG\r\n");
  EXPECT_THAT(ReadSimcol3d(tmp.path()),
              StatusIs(StatusCode::kDataLoss, HasSubstr("Depth_0002.png")));
}

TEST(Simcol3d, WriterRejectsANonPinholeCamera) {
  TempDir tmp;
  EXPECT_THAT(WriteSimcol3d(MakeSequence(1, testing::SmallScaramuzza()), tmp.path()),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("ResampleToPinhole")));
}

}  // namespace
}  // namespace colon3r::data
