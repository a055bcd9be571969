#include <cstdlib>

#include "colon3r/core/flags.hpp"
#include "colon3r/core/check.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

const std::vector<FlagSpec> kSpecs = {{"pred", "prediction file", false, true, ""},
                                      {"json", "print JSON", true, false, ""},
                                      {"frames", "frames", false, false, "8"}};

TEST(Flags, ParsesValuesSwitchesDefaultsAndPositionals) {
  const char* argv[] = {"colon3r", "metrics", "--pred", "p.st", "--json", "dir", "--frames=4"};
  ASSERT_OK_AND_ASSIGN(Flags f, Flags::Parse(7, argv, 2, kSpecs));
  EXPECT_EQ(f.Get("pred"), "p.st");
  EXPECT_TRUE(f.GetSwitch("json"));
  ASSERT_OK_AND_ASSIGN(long long frames, f.GetInt("frames"));
  EXPECT_EQ(frames, 4);
  EXPECT_EQ(f.positional(), std::vector<std::string>{"dir"});
  const char* argv2[] = {"colon3r", "metrics", "--pred", "p"};
  ASSERT_OK_AND_ASSIGN(Flags g, Flags::Parse(4, argv2, 2, kSpecs));
  EXPECT_EQ(g.Get("frames"), "8");
  EXPECT_FALSE(g.GetSwitch("json"));
}

TEST(Flags, RepeatedFlagKeepsEveryValueInOrder) {
  const char* argv[] = {"colon3r", "compare", "--pred", "a", "--pred=b", "--pred", "c"};
  ASSERT_OK_AND_ASSIGN(Flags f, Flags::Parse(7, argv, 2, kSpecs));
  EXPECT_EQ(f.GetAll("pred"), (std::vector<std::string>{"a", "b", "c"}));
  EXPECT_EQ(f.Get("pred"), "c");
  EXPECT_TRUE(f.GetAll("frames").empty());
}

TEST(Flags, ErrorsNameTheFlag) {
  const char* unknown[] = {"c", "m", "--pred", "p", "--prd", "x"};
  EXPECT_THAT(Flags::Parse(6, unknown, 2, kSpecs),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("unknown flag --prd")));
  const char* missing[] = {"c", "m", "--json"};
  EXPECT_THAT(Flags::Parse(3, missing, 2, kSpecs),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("missing required flag --pred")));
  const char* novalue[] = {"c", "m", "--pred"};
  EXPECT_THAT(Flags::Parse(3, novalue, 2, kSpecs),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("--pred expects a value")));
  const char* bad_int[] = {"c", "m", "--pred", "p", "--frames", "4x"};
  ASSERT_OK_AND_ASSIGN(Flags f, Flags::Parse(6, bad_int, 2, kSpecs));
  EXPECT_THAT(f.GetInt("frames"), StatusIs(StatusCode::kInvalidArgument, HasSubstr("'4x'")));
  EXPECT_THAT(f.GetIntAtLeast("frames", 0),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("'4x'")));
}

TEST(Flags, GetIntAtLeastEnforcesTheLowerBound) {
  const char* argv[] = {"c", "m", "--pred", "p", "--frames", "3"};
  ASSERT_OK_AND_ASSIGN(Flags f, Flags::Parse(6, argv, 2, kSpecs));
  ASSERT_OK_AND_ASSIGN(long long frames, f.GetIntAtLeast("frames", 3));
  EXPECT_EQ(frames, 3);
  EXPECT_THAT(f.GetIntAtLeast("frames", 4),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("--frames 3: must be >= 4")));
}

TEST(Logging, LevelFromConfigWithEnvironmentOverride) {
  ::unsetenv("COLON3R_LOG_LEVEL");
  ASSERT_OK(InitLogging("error"));
  EXPECT_EQ(GetLogger("gate")->level(), spdlog::level::err);
  ::setenv("COLON3R_LOG_LEVEL", "debug", 1);
  ASSERT_OK(InitLogging("error"));
  EXPECT_EQ(GetLogger("gate")->level(), spdlog::level::debug);
  EXPECT_EQ(GetLogger("teacher")->level(), spdlog::level::debug);
  EXPECT_EQ(GetLogger("gate").get(), GetLogger("gate").get());
  ::setenv("COLON3R_LOG_LEVEL", "chatty", 1);
  EXPECT_THAT(InitLogging(""), StatusIs(StatusCode::kInvalidArgument,
                                        HasSubstr("COLON3R_LOG_LEVEL: log level 'chatty'")));
  ::unsetenv("COLON3R_LOG_LEVEL");
  EXPECT_THAT(InitLogging("loud"), StatusIs(StatusCode::kInvalidArgument, HasSubstr("'loud'")));
  ASSERT_OK(InitLogging("warn"));
}

TEST(CheckDeathTest, FailedCheckAbortsWithTheMessage) {
  EXPECT_DEATH(
      {
        int frames = 1;
        COLON3R_CHECK(frames >= 2) << "frames=" << frames;
      },
      "frames >= 2 frames=1");
}

}  // namespace
}  // namespace colon3r
