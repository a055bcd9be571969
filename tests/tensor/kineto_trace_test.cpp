// KinetoTrace (kineto_trace.hpp): the trace of real work is a Chrome trace naming its operators;
// an error of the work ends it with that error and writes nothing.
#include "colon3r/tensor/kineto_trace.hpp"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "colon3r/testing/paths.hpp"

namespace colon3r {
namespace {

TEST(KinetoTrace, WritesAChromeTraceOfTheWorksOperators) {
  testing::TempDir dir;
  const std::string out = dir.File("trace.json");
  int calls = 0;
  const at::Tensor a = at::rand({64, 64});
  const Status s = KinetoTrace(
      [&] {
        ++calls;
        (void)at::mm(a, a).sum().item<float>();
        return OkStatus();
      },
      3, out);
  EXPECT_EQ(calls, 3);
  if (s.code() == StatusCode::kUnavailable && s.message().find("Kineto") != std::string::npos) {
    // A LibTorch without Kineto (Debian's): the error names the file, nothing is left behind.
    EXPECT_NE(s.message().find(out), std::string::npos) << s.message();
    EXPECT_FALSE(std::filesystem::exists(out));
    GTEST_SKIP() << s.message();
  }
  ASSERT_TRUE(s.ok()) << s.message();
  EXPECT_FALSE(std::filesystem::exists(out + ".partial"));
  std::ifstream in(out);
  ASSERT_TRUE(in.good());
  std::stringstream text;
  text << in.rdbuf();
  const nlohmann::json trace = nlohmann::json::parse(text.str());
  ASSERT_TRUE(trace.contains("traceEvents"));
  int mm = 0;
  for (const auto& e : trace["traceEvents"]) {
    if (e.value("name", "") == "aten::mm") ++mm;
  }
  EXPECT_EQ(mm, 3);
}

TEST(KinetoTrace, AnErrorOfTheWorkEndsItAndWritesNothing) {
  testing::TempDir dir;
  const std::string out = dir.File("trace.json");
  int calls = 0;
  const Status s = KinetoTrace(
      [&] {
        ++calls;
        return InvalidArgumentError("window 3: bad");
      },
      4, out);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "window 3: bad");
  EXPECT_EQ(calls, 1);
  EXPECT_FALSE(std::filesystem::exists(out));
  // The profiler is off again: a second trace runs (and is written where LibTorch can).
  int second = 0;
  const Status again = KinetoTrace(
      [&] {
        ++second;
        return OkStatus();
      },
      1, out);
  EXPECT_EQ(second, 1);
  EXPECT_TRUE(again.ok() || again.code() == StatusCode::kUnavailable) << again.message();
  EXPECT_EQ(std::filesystem::exists(out), again.ok());
}

}  // namespace
}  // namespace colon3r
