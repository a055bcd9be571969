#include "colon3r/core/status.hpp"

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::IsOk;
using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;
using ::testing::Not;

Result<int> ParsePositive(int v) {
  if (v <= 0) return InvalidArgumentError("value " + std::to_string(v) + ": expected > 0");
  return v;
}

Result<int> Doubled(int v) {
  ASSIGN_OR_RETURN(int x, ParsePositive(v));
  return 2 * x;
}

Status CheckBoth(int a, int b) {
  RETURN_IF_ERROR(ParsePositive(a));
  RETURN_IF_ERROR(ParsePositive(b).status().WithContext("second"));
  return OkStatus();
}

TEST(Status, DefaultIsOkAndErrorsKeepCodeAndMessage) {
  EXPECT_TRUE(Status().ok());
  EXPECT_EQ(Status().ToString(), "OK");
  const Status s = DataLossError("x.safetensors: truncated");
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_EQ(s.ToString(), "DATA_LOSS: x.safetensors: truncated");
  EXPECT_EQ(s.WithContext("loading").message(), "loading: x.safetensors: truncated");
}

TEST(Status, AssignOrReturnPropagatesTheFirstError) {
  ASSERT_OK_AND_ASSIGN(int v, Doubled(4));
  EXPECT_EQ(v, 8);
  EXPECT_THAT(Doubled(-3), StatusIs(StatusCode::kInvalidArgument, HasSubstr("value -3")));
}

TEST(Status, ReturnIfErrorAddsContext) {
  EXPECT_THAT(CheckBoth(1, 2), IsOk());
  EXPECT_THAT(CheckBoth(1, 0), StatusIs(StatusCode::kInvalidArgument, HasSubstr("second: value 0")));
  EXPECT_THAT(CheckBoth(-1, 0), Not(IsOk()));
}

TEST(Status, ResultFromOkStatusIsAnInternalError) {
  Result<int> r{OkStatus()};
  EXPECT_THAT(r, StatusIs(StatusCode::kInternal, HasSubstr("OK Status")));
}

TEST(StatusDeathTest, ValueOfFailedResultAborts) {
  Result<int> r = NotFoundError("missing tensor 'depth'");
  EXPECT_DEATH((void)r.value(), "missing tensor 'depth'");
}

}  // namespace
}  // namespace colon3r
