// gtest matchers for Status and Result<T>:
//   EXPECT_THAT(LoadConfig(path, &c), IsOk());
//   EXPECT_THAT(file.status(), StatusIs(StatusCode::kDataLoss, HasSubstr("truncated")));
//   ASSERT_OK_AND_ASSIGN(auto file, SafetensorsFile::Open(path));
#pragma once

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "colon3r/core/status.hpp"

namespace colon3r::testing {

inline const Status& GetStatus(const Status& s) { return s; }
template <typename T>
Status GetStatus(const Result<T>& r) { return r.status(); }

MATCHER(IsOk, "is OK") {
  const Status s = GetStatus(arg);
  if (!s.ok()) *result_listener << "status is " << s.ToString();
  return s.ok();
}

MATCHER_P2(StatusIs, code, message_matcher,
           std::string("has code ") + StatusCodeName(code) + " and a matching message") {
  const Status s = GetStatus(arg);
  *result_listener << "status is " << s.ToString();
  return s.code() == code &&
         ::testing::Matches(message_matcher)(s.message());
}

}  // namespace colon3r::testing

#define COLON3R_TESTING_CONCAT_(a, b) a##b
#define COLON3R_TESTING_CONCAT(a, b) COLON3R_TESTING_CONCAT_(a, b)
#define ASSERT_OK(expr) ASSERT_THAT((expr), ::colon3r::testing::IsOk())
#define EXPECT_OK(expr) EXPECT_THAT((expr), ::colon3r::testing::IsOk())
#define ASSERT_OK_AND_ASSIGN(lhs, expr) \
  ASSERT_OK_AND_ASSIGN_IMPL_(COLON3R_TESTING_CONCAT(result_, __LINE__), lhs, expr)
#define ASSERT_OK_AND_ASSIGN_IMPL_(result, lhs, expr) \
  auto result = (expr);                                \
  ASSERT_OK(result);                                   \
  lhs = std::move(result).value()
