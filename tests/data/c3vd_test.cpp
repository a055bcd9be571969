#include "colon3r/data/c3vd.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "colon3r/core/file_util.hpp"
#include "colon3r/data/image_io.hpp"
#include "colon3r/geometry/scaramuzza.hpp"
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
using ::colon3r::testing::IsOk;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;
using testing::MakeSequence;
using testing::MaxAbsDiff;
using testing::MaxPoseDiff;

constexpr double kDepthQuantumCm = 10.0 / 65535.0;

void WriteText(const std::string& path, const std::string& text) {
  fs::create_directories(fs::path(path).parent_path());
  std::ofstream(path) << text;
}

void ExpectGroundTruthMatches(const Sequence& in, const Sequence& out) {
  ASSERT_EQ(out.size(), in.size());
  ASSERT_EQ(out.depth_cm.size(), in.size());
  ASSERT_EQ(out.world_to_camera.size(), in.size());
  ASSERT_EQ(out.normals.size(), in.size());
  for (size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(MaxAbsDiff(out.rgb[i], in.rgb[i]), 0) << "frame " << i;
    // Truncation to the 100 mm / 65535 grid: never deeper, less than one quantum shallower.
    cv::Mat diff = in.depth_cm[i] - out.depth_cm[i];
    double lo, hi;
    cv::minMaxLoc(diff, &lo, &hi);
    EXPECT_GE(lo, -1e-6) << "frame " << i;
    EXPECT_LE(hi, kDepthQuantumCm + 1e-6) << "frame " << i;
    EXPECT_EQ(cv::countNonZero(out.valid[i] != in.valid[i]), 0) << "frame " << i;
    EXPECT_LE(MaxAbsDiff(out.normals[i], in.normals[i]), 3.1e-5) << "frame " << i;
    EXPECT_LE(MaxPoseDiff(out.world_to_camera[i], in.world_to_camera[i]), 1e-8) << "frame " << i;
  }
  ASSERT_TRUE(out.mesh.has_value());
  ASSERT_EQ(out.mesh->vertices.size(), in.mesh->vertices.size());
  for (size_t k = 0; k < in.mesh->vertices.size(); ++k) {
    EXPECT_LE((out.mesh->vertices[k] - in.mesh->vertices[k]).norm(), 1e-6);
  }
  EXPECT_EQ(out.mesh->faces, in.mesh->faces);
}

TEST(C3vd, V1PinholeRoundTripKeepsGroundTruthWithinQuantisation) {
  TempDir tmp;
  const Sequence seq = MakeSequence(3, testing::SmallPinhole());
  ASSERT_OK(WriteC3vd(seq, tmp.File("seq")));
  for (const char* name : {"0000_color.png", "0002_depth.tiff", "0001_normals.tiff", "pose.txt",
                           "coverage_mesh.obj", "camera_intrinsics.txt"}) {
    EXPECT_TRUE(fs::exists(tmp.File("seq/") + name)) << name;
  }
  // The on-disk encodings of DATASETS.md §1.3.
  const cv::Mat depth = ReadOrEmpty(tmp.File("seq/0000_depth.tiff"));
  EXPECT_EQ(depth.type(), CV_16UC1);
  EXPECT_EQ(depth.at<uint16_t>(1, 2), 0);
  const cv::Mat normals = ReadOrEmpty(tmp.File("seq/0000_normals.tiff"));
  EXPECT_EQ(normals.type(), CV_16UC3);

  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadC3vd(tmp.File("seq")));
  EXPECT_EQ(back.name, "seq");
  ExpectGroundTruthMatches(seq, back);
  EXPECT_EQ(back.camera.model, CameraSpec::Model::kPinhole);
  EXPECT_DOUBLE_EQ(back.camera.fx, seq.camera.fx);
  EXPECT_DOUBLE_EQ(back.camera.fy, seq.camera.fy);
  EXPECT_DOUBLE_EQ(back.camera.cx, seq.camera.cx);
  EXPECT_DOUBLE_EQ(back.camera.cy, seq.camera.cy);
}

TEST(C3vd, V2LayoutScaramuzzaRoundTrip) {
  TempDir tmp;
  const Sequence seq = MakeSequence(2, testing::SmallScaramuzza());
  C3vdWriteOptions options;
  options.v2_layout = true;
  ASSERT_OK(WriteC3vd(seq, tmp.File("c1_cecum_t1_v1"), options));
  EXPECT_TRUE(fs::exists(tmp.File("c1_cecum_t1_v1/rgb/0001.png")));
  EXPECT_TRUE(fs::exists(tmp.File("c1_cecum_t1_v1/depth/0001_depth.tiff")));
  EXPECT_TRUE(fs::exists(tmp.File("c1_cecum_t1_v1/normals/0001_normals.tiff")));
  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadC3vd(tmp.File("c1_cecum_t1_v1")));
  ExpectGroundTruthMatches(seq, back);
  ASSERT_EQ(back.camera.model, CameraSpec::Model::kScaramuzza);
  const auto& p = back.camera.scaramuzza;
  const auto& q = seq.camera.scaramuzza;
  EXPECT_EQ(p.width, q.width);
  EXPECT_EQ(p.height, q.height);
  for (auto [a, b] : {std::pair{p.cx, q.cx},
                      {p.cy, q.cy},
                      {p.a0, q.a0},
                      {p.a2, q.a2},
                      {p.a3, q.a3},
                      {p.a4, q.a4},
                      {p.c, q.c},
                      {p.d, q.d},
                      {p.e, q.e}}) {
    EXPECT_DOUBLE_EQ(a, b);
  }
}

TEST(C3vd, ReadsUnpaddedColourNamesInNumericOrder) {
  TempDir tmp;
  const Sequence seq = MakeSequence(12, testing::SmallPinhole(16, 12));
  C3vdWriteOptions options;
  options.unpadded_color_names = true;
  options.write_normals = false;
  ASSERT_OK(WriteC3vd(seq, tmp.File("cecum_t1_a"), options));
  EXPECT_TRUE(fs::exists(tmp.File("cecum_t1_a/10_color.png")));
  EXPECT_TRUE(fs::exists(tmp.File("cecum_t1_a/0010_depth.tiff")));
  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadC3vd(tmp.File("cecum_t1_a")));
  ASSERT_EQ(back.size(), 12u);
  EXPECT_TRUE(back.normals.empty());
  for (size_t i = 0; i < 12; ++i) {
    EXPECT_EQ(MaxAbsDiff(back.rgb[i], seq.rgb[i]), 0) << "frame " << i;  // "10" after "9"
    EXPECT_LE(MaxPoseDiff(back.world_to_camera[i], seq.world_to_camera[i]), 1e-8);
  }
}

TEST(C3vd, FrameRangeLoadsOnlyThoseFrames) {
  TempDir tmp;
  const Sequence seq = MakeSequence(5, testing::SmallPinhole(16, 12));
  ASSERT_OK(WriteC3vd(seq, tmp.path()));
  C3vdReadOptions options;
  options.range = {2, 2};
  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadC3vd(tmp.path(), options));
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(MaxAbsDiff(back.rgb[0], seq.rgb[2]), 0);
  EXPECT_LE(MaxPoseDiff(back.world_to_camera[1], seq.world_to_camera[3]), 1e-8);
  ASSERT_OK_AND_ASSIGN(const int64_t count, CountC3vdFrames(tmp.path()));
  EXPECT_EQ(count, 5);
  options.range = {5, 1};
  EXPECT_THAT(ReadC3vd(tmp.path(), options), StatusIs(StatusCode::kOutOfRange, HasSubstr("5")));
}

TEST(C3vd, ParsesAHandWrittenColumnMajorCameraToWorldLineInMm) {
  // Camera-to-world: rotation of +90 degrees about z, camera centre (10, 20, 30) mm.
  ASSERT_OK_AND_ASSIGN(
      const auto poses,
      ParseC3vdPoses("0,1,0,0,-1,0,0,0,0,0,1,0,10,20,30,1\n1,0,0,0,0,1,0,0,0,0,1,0,0,0,-5,1\n",
                     "pose.txt"));
  ASSERT_EQ(poses.size(), 2u);
  Eigen::Matrix3d r_c2w;
  r_c2w << 0, -1, 0, 1, 0, 0, 0, 0, 1;  // columns are file fields 1-3, 5-7, 9-11
  const Pose& p = poses[0];
  EXPECT_LE((p.leftCols<3>() - r_c2w.transpose()).cwiseAbs().maxCoeff(), 1e-12);
  const Eigen::Vector3d centre = -p.leftCols<3>().transpose() * p.col(3);
  EXPECT_LE((centre - Eigen::Vector3d(1, 2, 3)).norm(), 1e-12);  // cm
  EXPECT_LE((poses[1].col(3) - Eigen::Vector3d(0, 0, 0.5)).norm(), 1e-12);
  // Formatting writes the same convention back.
  ASSERT_OK_AND_ASSIGN(const auto again, ParseC3vdPoses(FormatC3vdPoses(poses), "x"));
  EXPECT_LE(MaxPoseDiff(again[0], poses[0]), 1e-12);
}

TEST(C3vd, PoseLineWithTwelveNumbersFailsNamingFileAndLine) {
  EXPECT_THAT(
      ParseC3vdPoses("1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1\n1,0,0,0,0,1,0,0,0,0,1,0\n", "seq/pose.txt"),
      StatusIs(StatusCode::kDataLoss,
               HasSubstr("seq/pose.txt line 2: expected 16 comma-separated numbers, got 12")));
  EXPECT_THAT(ParseC3vdPoses("1,0,0,0,0,1,0,0,0,0,1,0,0,abc,0,1\n", "pose.txt"),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("pose.txt line 1 field 14"), HasSubstr("'abc'"))));
  // Row-major (translation in fields 4, 8, 12) is rejected, naming the convention.
  EXPECT_THAT(ParseC3vdPoses("1,0,0,10,0,1,0,20,0,0,1,30,0,0,0,1\n", "pose.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("column-major camera-to-world")));
}

TEST(C3vd, TruncatedPoseFileFailsNamingIt) {
  TempDir tmp;
  const Sequence seq = MakeSequence(3, testing::SmallPinhole(16, 12));
  ASSERT_OK(WriteC3vd(seq, tmp.path()));
  std::string text = *ReadFileToString(tmp.File("pose.txt"));
  text = text.substr(0, text.find('\n') + 1);  // one line for three frames
  WriteText(tmp.File("pose.txt"), text);
  EXPECT_THAT(ReadC3vd(tmp.path()),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("pose.txt: has 1 lines"), HasSubstr("needs line 2"))));
}

TEST(C3vd, TruncatedDepthTiffFailsNamingTheFile) {
  TempDir tmp;
  const Sequence seq = MakeSequence(2, testing::SmallPinhole(16, 12));
  ASSERT_OK(WriteC3vd(seq, tmp.path()));
  const std::string path = tmp.File("0001_depth.tiff");
  const std::string bytes = *ReadFileToString(path);
  WriteText(path, bytes.substr(0, 40));
  EXPECT_THAT(ReadC3vd(tmp.path()), StatusIs(StatusCode::kDataLoss, HasSubstr("0001_depth.tiff")));
}

TEST(C3vd, DepthMissingForOneFrameFailsNamingTheExpectedFile) {
  TempDir tmp;
  ASSERT_OK(WriteC3vd(MakeSequence(3, testing::SmallPinhole(16, 12)), tmp.path()));
  fs::remove(tmp.File("0001_depth.tiff"));
  EXPECT_THAT(ReadC3vd(tmp.path()),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("frame 1 has no depth"), HasSubstr("0001_depth.tiff"))));
}

TEST(C3vd, DepthEncodingIsTheRenderers) {
  cv::Mat cm(1, 5, CV_32FC1);
  cm.at<float>(0) = 2.5f;   // 25 mm -> trunc(65535 / 4) = 16383
  cm.at<float>(1) = 0.0f;   // no hit
  cm.at<float>(2) = 12.0f;  // >= 100 mm saturates
  cm.at<float>(3) = 10.0f;
  cm.at<float>(4) = -1.0f;
  const cv::Mat u16 = EncodeC3vdDepth(cm);
  EXPECT_EQ(u16.at<uint16_t>(0), 16383);
  EXPECT_EQ(u16.at<uint16_t>(1), 0);
  EXPECT_EQ(u16.at<uint16_t>(2), 65535);
  EXPECT_EQ(u16.at<uint16_t>(3), 65535);
  EXPECT_EQ(u16.at<uint16_t>(4), 0);
  cv::Mat raw(1, 3, CV_16UC1);
  raw.at<uint16_t>(0) = 16384;  // DATASETS.md: 16384 -> 25 mm
  raw.at<uint16_t>(1) = 65535;
  raw.at<uint16_t>(2) = 0;
  const cv::Mat back = DecodeC3vdDepth(raw);
  EXPECT_NEAR(back.at<float>(0), 2.5, 1e-3);
  EXPECT_EQ(back.at<float>(1), 0.0f);  // saturated = invalid
  EXPECT_EQ(back.at<float>(2), 0.0f);
}

constexpr char kV2Intrinsics[] =
    "; omnidirectional camera intrinsics\n"
    "width = 1350\nheight = 1080\ncx = 677.739464094188\ncy = 543.057997844875\n"
    "a0 = 767.733695862103\na1 = 0.0\na2 = -0.000592506426558248\na3 = -2.69440266600040e-07\n"
    "a4 = -2.16380341010063e-10\nc = 0.9999\nd = 1.10e-4\ne = -1.83e-4\n";

TEST(C3vd, ParsesTheV2CameraIntrinsicsFile) {
  ASSERT_OK_AND_ASSIGN(const auto p, ParseC3vdIntrinsics(kV2Intrinsics, "camera_intrinsics.txt"));
  EXPECT_EQ(p.width, 1350);
  EXPECT_EQ(p.height, 1080);
  EXPECT_DOUBLE_EQ(p.cx, 677.739464094188);
  EXPECT_DOUBLE_EQ(p.a2, -0.000592506426558248);
  EXPECT_DOUBLE_EQ(p.a4, -2.16380341010063e-10);
  EXPECT_DOUBLE_EQ(p.e, -1.83e-4);
  EXPECT_EQ(C3vdCameraSpec(p).model, CameraSpec::Model::kScaramuzza);
  // key=value without blanks, a section header, '#' comments and CRLF line ends.
  std::string variant = "[Camera]\r\n# comment\r\n";
  for (const auto& line : {"width=1350", "height=1080", "cx=1", "cy=2", "a0=700", "a1=0", "a2=0",
                           "a3=0", "a4=0", "c=1", "d=0", "e=0"}) {
    variant += std::string(line) + "\r\n";
  }
  ASSERT_OK_AND_ASSIGN(const auto q, ParseC3vdIntrinsics(variant, "x.txt"));
  EXPECT_DOUBLE_EQ(q.a0, 700);
  // Round trip through the writer's format.
  ASSERT_OK_AND_ASSIGN(const auto r, ParseC3vdIntrinsics(FormatC3vdIntrinsics(p), "y"));
  EXPECT_DOUBLE_EQ(r.a3, p.a3);
  EXPECT_DOUBLE_EQ(r.cy, p.cy);
}

TEST(C3vd, MalformedIntrinsicsFailNamingLineOrKey) {
  EXPECT_THAT(ParseC3vdIntrinsics("width = 1350\nheight 1080\n", "cal.txt"),
              StatusIs(StatusCode::kDataLoss,
                       HasSubstr("cal.txt line 2: expected 'key = value', got 'height 1080'")));
  EXPECT_THAT(ParseC3vdIntrinsics("width = 1350\ncx = x1\n", "cal.txt"),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("cal.txt line 2 key 'cx'"), HasSubstr("'x1'"))));
  std::string missing = kV2Intrinsics;
  missing.erase(missing.find("a3 ="), missing.find("a4 =") - missing.find("a3 ="));
  EXPECT_THAT(ParseC3vdIntrinsics(missing, "cal.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("cal.txt: missing key 'a3'")));
}

TEST(C3vd, CalibrationIsFoundUpToTwoFoldersAboveElseExplicitElseV1) {
  TempDir tmp;
  const std::string seq_dir = tmp.File("data/c3vdv2/c1_cecum_t1_v1");
  fs::create_directories(seq_dir);
  // None anywhere: the v1 values.
  ASSERT_OK_AND_ASSIGN(const auto v1, FindC3vdCalibration(seq_dir));
  EXPECT_DOUBLE_EQ(v1.cx, geometry::ScaramuzzaParams::C3vdV1().cx);
  // Two folders above.
  WriteText(tmp.File("data/camera_intrinsics.txt"), kV2Intrinsics);
  ASSERT_OK_AND_ASSIGN(const auto up2, FindC3vdCalibration(seq_dir + "/"));
  EXPECT_DOUBLE_EQ(up2.cx, 677.739464094188);
  // An explicit file wins over the folders.
  std::string other = kV2Intrinsics;
  other.replace(other.find("cx = 677.739464094188"), 21, "cx = 600.5");
  WriteText(tmp.File("other.txt"), other);
  ASSERT_OK_AND_ASSIGN(const auto expl, FindC3vdCalibration(seq_dir, tmp.File("other.txt")));
  EXPECT_DOUBLE_EQ(expl.cx, 600.5);
  // Three folders above is too far.
  fs::create_directories(tmp.File("data/c3vdv2/a/b"));
  ASSERT_OK_AND_ASSIGN(const auto far, FindC3vdCalibration(tmp.File("data/c3vdv2/a/b")));
  EXPECT_DOUBLE_EQ(far.cx, geometry::ScaramuzzaParams::C3vdV1().cx);
}

TEST(C3vd, CalibrationOfAnotherSizeFails) {
  TempDir tmp;
  ASSERT_OK(WriteC3vd(MakeSequence(1, testing::SmallPinhole(16, 12)), tmp.File("s")));
  fs::remove(tmp.File("s/camera_intrinsics.txt"));  // -> v1 at 1350 x 1080
  EXPECT_THAT(ReadC3vd(tmp.File("s")), StatusIs(StatusCode::kFailedPrecondition,
                                                AllOf(HasSubstr("16x12"), HasSubstr("1350x1080"))));
}

TEST(C3vd, ReadsASequenceNestedOneFolderDown) {
  TempDir tmp;
  const Sequence seq = MakeSequence(2, testing::SmallPinhole(16, 12));
  ASSERT_OK(WriteC3vd(seq, tmp.File("c1_cecum_t1_v3/c1_cecum_t1_v3")));
  ASSERT_OK_AND_ASSIGN(const Sequence back, ReadC3vd(tmp.File("c1_cecum_t1_v3")));
  EXPECT_EQ(back.size(), 2u);
  EXPECT_THAT(ReadC3vd(tmp.File("nothing")), StatusIs(StatusCode::kNotFound, HasSubstr("nothing")));
}

TEST(C3vd, ObjMeshParsesC3vdFacesAndRejectsBadIndices) {
  ASSERT_OK_AND_ASSIGN(const Mesh mesh,
                       ParseObjMesh("# c\nv 0 0 10\nv 10 0 10\nv 0 10 10\nv 10 10 20\n"
                                    "vt 0.0 0.0\nvt 1.0 1.0\nf 1/1 2/1 3/2\nf 2//1 4 -2\n",
                                    "m.obj"));
  ASSERT_EQ(mesh.vertices.size(), 4u);
  EXPECT_FLOAT_EQ(mesh.vertices[3].z(), 2.0f);  // mm -> cm
  ASSERT_EQ(mesh.faces.size(), 2u);
  EXPECT_EQ(mesh.faces[1], Eigen::Vector3i(1, 3, 2));
  EXPECT_THAT(
      ParseObjMesh("v 0 0 0\nv 1 0 0\nf 1 2 3\n", "m.obj"),
      StatusIs(StatusCode::kDataLoss, HasSubstr("m.obj line 3: vertex index 3 outside [1, 2]")));
  EXPECT_THAT(ParseObjMesh("v 0 0\n", "m.obj"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("m.obj line 1")));
}

TEST(C3vd, V1AndV2SequenceNamesMapBothWays) {
  EXPECT_EQ(C3vdV2NameOf("cecum_t1_a"), "c0_cecum_t1_v1");
  EXPECT_EQ(C3vdV2NameOf("cecum_t2_c"), "c0_cecum_t2_v3");
  EXPECT_EQ(C3vdV2NameOf("desc_t4_a"), "c0_descending_t4_v1");
  EXPECT_EQ(C3vdV1NameOf("c0_transverse_t4_v2"), "trans_t4_b");
  EXPECT_FALSE(C3vdV2NameOf("colon").has_value());
}

TEST(C3vd, PinholeIsStoredAsAnExactlyEquivalentScaramuzzaCalibration) {
  const CameraSpec pin = testing::SmallPinhole();
  const geometry::ScaramuzzaParams p = C3vdCalibrationOf(pin);
  ASSERT_OK(p.Validate());
  for (const Eigen::Vector3d& x : {Eigen::Vector3d(0.3, -0.2, 2.0), Eigen::Vector3d(-1, 0.5, 3)}) {
    const auto uv = geometry::ScaramuzzaProjectScalar(p, x);
    ASSERT_TRUE(uv.has_value());
    EXPECT_NEAR(uv->x(), pin.fx * x.x() / x.z() + pin.cx, 1e-9);
    EXPECT_NEAR(uv->y(), pin.fy * x.y() / x.z() + pin.cy, 1e-9);
  }
}

}  // namespace
}  // namespace colon3r::data
