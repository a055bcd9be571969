#include "colon3r/data/windows.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <map>

#include "colon3r/data/c3vd.hpp"
#include "colon3r/data/simcol3d.hpp"
#include "colon3r/data/window_dataset.hpp"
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

std::string ProtocolPath(const std::string& name) {
  return std::string(COLON3R_SOURCE_DIR) + "/configs/protocols/" + name;
}

TEST(Windows, StrideWindowsDropThePartialLastWindow) {
  ASSERT_OK_AND_ASSIGN(const auto disjoint, StrideWindows("s", 20, 8, 8));
  ASSERT_EQ(disjoint.size(), 2u);
  EXPECT_EQ(disjoint[1], (WindowSpec{"s", 8, 8}));
  ASSERT_OK_AND_ASSIGN(const auto overlapping, StrideWindows("s", 20, 8, 4));
  ASSERT_EQ(overlapping.size(), 4u);
  EXPECT_EQ(overlapping.back().start, 12);
  ASSERT_OK_AND_ASSIGN(const auto none, StrideWindows("s", 7, 8, 8));
  EXPECT_TRUE(none.empty());
  EXPECT_THAT(StrideWindows("s", 20, 8, 0),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("stride = 0")));
}

TEST(Windows, ParsesAProtocolFile) {
  ASSERT_OK_AND_ASSIGN(const Protocol p,
                       ParseProtocol("# held out\nformat: simcol3d\nwindow_frames: 4\n\n"
                                     "SyntheticColon_III/Frames_O1 0   # first\n"
                                     "SyntheticColon_III/Frames_O1 4\nother 10\n",
                                     "p.txt"));
  EXPECT_EQ(p.format, DatasetFormat::kSimcol3d);
  EXPECT_EQ(p.window_frames, 4);
  ASSERT_EQ(p.windows.size(), 3u);
  EXPECT_EQ(p.windows[1], (WindowSpec{"SyntheticColon_III/Frames_O1", 4, 4}));
  EXPECT_EQ(p.Sequences(), (std::vector<std::string>{"SyntheticColon_III/Frames_O1", "other"}));
}

TEST(Windows, MalformedProtocolFailsNamingFileAndLine) {
  const std::string head = "format: c3vd\nwindow_frames: 8\n";
  EXPECT_THAT(
      ParseProtocol(head + "seq 0\nseq 8 9\n", "p.txt"),
      StatusIs(StatusCode::kDataLoss,
               HasSubstr("p.txt line 4: expected '<sequence> <start_frame>', got 3 fields")));
  EXPECT_THAT(ParseProtocol(head + "seq eight\n", "p.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("p.txt line 3 start_frame")));
  EXPECT_THAT(ParseProtocol("format: c3vd\nframes: 8\n", "p.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("p.txt line 2: unknown key 'frames'")));
  EXPECT_THAT(ParseProtocol("format: kitti\n", "p.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("p.txt line 1: dataset format 'kitti'")));
  EXPECT_THAT(ParseProtocol("format: c3vd\nseq 0\n", "p.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("missing header 'window_frames")));
  EXPECT_THAT(ParseProtocol(head + "seq -1\n", "p.txt"),
              StatusIs(StatusCode::kDataLoss, HasSubstr("p.txt line 3: start_frame = -1")));
}

TEST(Windows, ShippedProtocolsHaveThePapersWindowCounts) {
  ASSERT_OK_AND_ASSIGN(const Protocol c3vd, ReadProtocol(ProtocolPath("c3vd_heldout.txt")));
  EXPECT_EQ(c3vd.format, DatasetFormat::kC3vd);
  EXPECT_EQ(c3vd.window_frames, 8);
  EXPECT_EQ(c3vd.windows.size(), 113u);
  EXPECT_EQ(c3vd.Sequences().size(), 6u);

  ASSERT_OK_AND_ASSIGN(const Protocol simcol, ReadProtocol(ProtocolPath("simcol3d_iii.txt")));
  EXPECT_EQ(simcol.format, DatasetFormat::kSimcol3d);
  EXPECT_EQ(simcol.windows.size(), 225u);
  std::map<std::string, std::vector<int64_t>> starts;
  for (const auto& w : simcol.windows) starts[w.sequence].push_back(w.start);
  ASSERT_EQ(starts.size(), 3u);
  for (const auto& [sequence, s] : starts) {
    EXPECT_EQ(s.size(), 75u) << sequence;
    for (size_t k = 1; k < s.size(); ++k)
      EXPECT_GE(s[k] - s[k - 1], 8) << "overlap in " << sequence;
    EXPECT_LE(s.back() + 8, 1201) << sequence;  // 1201 frames per III trajectory
  }

  ASSERT_OK_AND_ASSIGN(const Protocol invivo, ReadProtocol(ProtocolPath("invivo.txt")));
  EXPECT_EQ(invivo.format, DatasetFormat::kVideo);
  EXPECT_EQ(invivo.windows.size(), 21u);
}

TEST(Windows, LoadWindowReadsOnlyTheWindowsFrames) {
  TempDir tmp;
  const Sequence seq = MakeSequence(10, testing::SmallPinhole(16, 12));
  ASSERT_OK(WriteC3vd(seq, tmp.File("c0_cecum_t1_v1")));
  // The v1 name of the protocol finds the v2-named folder.
  ASSERT_OK_AND_ASSIGN(
      const Protocol p,
      ParseProtocol("format: c3vd\nwindow_frames: 4\ncecum_t1_a 3\ncecum_t1_a 7\n", "p.txt"));
  ASSERT_OK_AND_ASSIGN(const Sequence window, LoadWindow(p.format, tmp.path(), p.windows[0]));
  ASSERT_EQ(window.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(MaxAbsDiff(window.rgb[i], seq.rgb[3 + i]), 0);
    EXPECT_LE(MaxPoseDiff(window.world_to_camera[i], seq.world_to_camera[3 + i]), 1e-8);
  }
  EXPECT_THAT(LoadWindow(p.format, tmp.path(), p.windows[1]),
              StatusIs(StatusCode::kOutOfRange, HasSubstr("has only 3 frames")));
}

TEST(Windows, SliceSequenceCutsEveryPerFrameField) {
  const Sequence seq = MakeSequence(5, testing::SmallPinhole(16, 12));
  ASSERT_OK_AND_ASSIGN(const Sequence s, SliceSequence(seq, 1, 3));
  EXPECT_EQ(s.size(), 3u);
  EXPECT_EQ(s.depth_cm.size(), 3u);
  EXPECT_EQ(s.normals.size(), 3u);
  EXPECT_EQ(s.valid.size(), 3u);
  EXPECT_LE(MaxPoseDiff(s.world_to_camera[0], seq.world_to_camera[1]), 0);
  EXPECT_TRUE(s.mesh.has_value());
  EXPECT_THAT(SliceSequence(seq, 3, 3), StatusIs(StatusCode::kOutOfRange, HasSubstr("[3, 6)")));
}

TEST(Windows, DatasetEntryPointsDispatchByFormat) {
  TempDir tmp;
  const Sequence seq = MakeSequence(3, testing::SmallPinhole(16, 12));
  for (const char* name : {"c3vd", "simcol3d", "video"}) {
    ASSERT_OK_AND_ASSIGN(const DatasetFormat format, ParseDatasetFormat(name));
    EXPECT_STREQ(DatasetFormatName(format), name);
    const std::string dir = tmp.File(name);
    ASSERT_OK(WriteDataset(format, seq, dir));
    ASSERT_OK_AND_ASSIGN(const int64_t n, CountDatasetFrames(format, dir));
    EXPECT_EQ(n, 3) << name;
    ASSERT_OK_AND_ASSIGN(const Sequence back, ReadDataset(format, dir, {1, 2}));
    EXPECT_EQ(back.size(), 2u) << name;
    ASSERT_EQ(back.world_to_camera.size(), 2u) << name;
    EXPECT_LE(MaxPoseDiff(back.world_to_camera[0], seq.world_to_camera[1]), 1e-8) << name;
  }
  EXPECT_THAT(ParseDatasetFormat("kitti"),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("kitti")));
}

// A dataset given with the wrong --format is refused, not read as something else (a C3VD folder
// as an image-folder video would be 12 "frames" of colour, depth and normal images); the format
// is detected where the layout is unambiguous; a root with both labeled layouts is refused.
TEST(Windows, EachLayoutIsDetectedAndAMismatchOrAMixIsRefusedNamingIt) {
  TempDir tmp;
  const Sequence seq = MakeSequence(4, testing::SmallPinhole(16, 12));
  for (const char* name : {"c3vd", "simcol3d", "video"}) {
    ASSERT_OK_AND_ASSIGN(const DatasetFormat format, ParseDatasetFormat(name));
    const std::string root = tmp.File(std::string("root_") + name);
    ASSERT_OK(WriteDataset(format, seq, root + "/seq1"));
    ASSERT_OK_AND_ASSIGN(const DatasetFormat detected, DetectDatasetFormat(root));
    EXPECT_EQ(detected, format) << name;
    ASSERT_OK_AND_ASSIGN(const DatasetFormat resolved, ResolveDatasetFormat("", root));
    EXPECT_EQ(resolved, format) << name;
    EXPECT_OK(CheckSequenceLayout(format, root + "/seq1"));
  }
  const std::string c3vd = tmp.File("root_c3vd") + "/seq1";
  EXPECT_THAT(ReadDataset(DatasetFormat::kVideo, c3vd).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("is a c3vd sequence, not a video")));
  EXPECT_THAT(DiscoverSequences(DatasetFormat::kVideo, tmp.File("root_c3vd")).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("use --format c3vd")));
  EXPECT_THAT(ReadDataset(DatasetFormat::kVideo, tmp.File("root_simcol3d") + "/seq1").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("simcol3d sequence")));
  EXPECT_THAT(ReadDataset(DatasetFormat::kC3vd, tmp.File("root_video") + "/seq1").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("found the layout of: video")));

  // One root, both labeled layouts.
  const std::string mixed = tmp.File("mixed");
  ASSERT_OK(WriteDataset(DatasetFormat::kC3vd, seq, mixed + "/a"));
  ASSERT_OK(WriteDataset(DatasetFormat::kSimcol3d, seq, mixed + "/b"));
  EXPECT_THAT(DetectDatasetFormat(mixed).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("several layouts: c3vd")));
  // One folder, both labeled layouts.
  ASSERT_OK(WriteDataset(DatasetFormat::kSimcol3d, seq, mixed + "/a"));
  EXPECT_THAT(ReadDataset(DatasetFormat::kC3vd, mixed + "/a").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("mixed folder")));
  EXPECT_THAT(DetectDatasetFormat(tmp.File("nothing")).status(),
              StatusIs(StatusCode::kNotFound, HasSubstr("does not exist")));
}

}  // namespace
}  // namespace colon3r::data
