// The live map end to end (real processes, real DDS on loopback): `colon3r launch` of the tiny
// lockstep run with a live video source, so that colon3r-ingest plays the video at its frame rate
// into colon3r/LiveWindow and colon3r-mapper maps every window with the adapting teacher, while
// the five training services run as usual. The training result must stay the single process's,
// bit for bit, and the map directory must hold a readable map of the whole video.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>

#include "colon3r/mapping/map_io.hpp"
#include "services_fixture.hpp"

namespace colon3r {
namespace {

using ::testing::HasSubstr;

TEST_F(ServicesTest, ALiveVideoIsMappedWhileTheRunAdaptsAndLockstepStaysExact) {
  // The fixture's target video: 12 frames; windows of 4 every 2 frames (map.stride 0 = half).
  const std::string video = root_ + "/data/invivo/video.avi";
  Prepare("live_map", 71, "live { kind: \"video_file\" uri: \"" + video + "\" fps: 25 }");
  const CommandResult r = RunCommand("COLON3R_LOG_LEVEL=info " + LaunchCommand(), true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameAsSingleProcess();

  const std::string map_dir = run_dir_ + "/maps/live-colon3r";
  const std::string mapper_log = ReadFile(run_dir_ + "/logs/services/mapper.log");
  EXPECT_THAT(mapper_log, HasSubstr("end of stream: windows=5 frames=12 dropped=0"));
  const nlohmann::json map = nlohmann::json::parse(ReadFile(map_dir + "/map.json"), nullptr, false);
  ASSERT_TRUE(map.is_object()) << mapper_log;
  // Work QoS on colon3r/LiveWindow: every window reaches the mapper, none is overwritten.
  EXPECT_EQ(map["summary"]["windows"], 5) << mapper_log;
  EXPECT_EQ(map["summary"]["frames"], 12);
  EXPECT_GT(map["summary"]["points"].get<int64_t>(), 0);

  auto cloud = mapping::ReadPointCloudPly(map_dir + "/map.ply");
  ASSERT_TRUE(cloud.ok()) << cloud.status().ToString();
  EXPECT_EQ(cloud->points.size(0), map["summary"]["points"].get<int64_t>());
  auto trajectory = mapping::ReadTumTrajectory(map_dir + "/trajectory.txt");
  ASSERT_TRUE(trajectory.ok()) << trajectory.status().ToString();
  EXPECT_EQ(trajectory->size(), 12u);
  EXPECT_TRUE(fs::exists(map_dir + "/map.png"));

  // The mapper is one of the supervised services, and it finished.
  const nlohmann::json services = Services();
  bool mapper_done = false;
  for (const auto& s : services["services"]) {
    if (s["name"] == "mapper") mapper_done = s["state"] == "done";
  }
  EXPECT_TRUE(mapper_done) << services.dump();
}

}  // namespace
}  // namespace colon3r
