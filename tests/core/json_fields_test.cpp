#include "colon3r/core/json_fields.hpp"

#include <cmath>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

JsonFields Fields(const char* text) {
  auto f = JsonFields::Parse(text, "state.safetensors: metadata 'gate'", StatusCode::kDataLoss);
  EXPECT_TRUE(f.ok()) << f.status();
  return std::move(f).value();
}

TEST(JsonFields, ReadsEveryTypeOurWritersWrite) {
  const JsonFields f = Fields(
      R"({"update": 12, "neg": -3, "bits": 18446744073709551615, "ok": true, "s_k": 0.25,
          "nan": null, "name": "ema", "inner": {"k": 7}})");
  EXPECT_EQ(*f.Int("update"), 12);
  EXPECT_EQ(*f.Int("neg"), -3);
  EXPECT_EQ(*f.Uint("bits"), 18446744073709551615ull);
  EXPECT_TRUE(*f.Bool("ok"));
  EXPECT_EQ(*f.Number("s_k"), 0.25);
  EXPECT_EQ(*f.Number("update"), 12.0);
  EXPECT_TRUE(std::isnan(*f.Number("nan")));
  EXPECT_EQ(*f.String("name"), "ema");
  EXPECT_EQ(*f.Int("missing", -1), -1);
  EXPECT_EQ(*f.String("missing", "x"), "x");
  EXPECT_EQ(*f.Object("inner")->Int("k"), 7);
}

// What nlohmann's value() / get() would throw on, or cast with undefined behaviour, is a Status
// with the caller's code naming the input, the field and what was expected.
TEST(JsonFields, WrongTypesAndNumbersThatDoNotFitAreErrorsNotExceptions) {
  const JsonFields f = Fields(
      R"({"s": "12", "f": 1e300, "big": 9223372036854775808, "neg": -1, "int_as_float": 3.0,
          "arr": [1], "inner": {"k": "x"}})");
  EXPECT_THAT(f.Int("s").status(),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("state.safetensors: metadata 'gate'"),
                             HasSubstr("field 's' = \"12\": expected an integer, found string"))));
  EXPECT_THAT(f.Int("s", 0).status(), StatusIs(StatusCode::kDataLoss, HasSubstr("expected an integer")));  // present: checked
  EXPECT_THAT(f.Int("f").status(), StatusIs(StatusCode::kDataLoss, HasSubstr("fractional")));
  EXPECT_THAT(f.Int("big").status(), StatusIs(StatusCode::kDataLoss, HasSubstr("fits 64 bits")));
  EXPECT_THAT(f.Int("int_as_float").status(),
              StatusIs(StatusCode::kDataLoss, HasSubstr("expected an integer")));
  EXPECT_THAT(f.Uint("neg").status(), StatusIs(StatusCode::kDataLoss, HasSubstr("non-negative")));
  EXPECT_THAT(f.Bool("s").status(), StatusIs(StatusCode::kDataLoss, HasSubstr("true or false")));
  EXPECT_THAT(f.Number("arr").status(), StatusIs(StatusCode::kDataLoss, HasSubstr("array")));
  EXPECT_THAT(f.String("f").status(), StatusIs(StatusCode::kDataLoss, HasSubstr("a string")));
  EXPECT_THAT(f.Int("absent").status(),
              StatusIs(StatusCode::kDataLoss, HasSubstr("field 'absent' is missing")));
  EXPECT_THAT(f.Object("s").status(), StatusIs(StatusCode::kDataLoss, HasSubstr("an object")));
  EXPECT_THAT(f.Object("inner")->Int("k").status(),
              StatusIs(StatusCode::kDataLoss, HasSubstr("field 'inner': field 'k'")));
}

TEST(JsonFields, TextThatIsNotOneObjectIsRefusedWithTheCallersCode) {
  for (const char* text : {"", "{", "[1,2]", "12", "\"x\"", "{} {}", "{\"a\":1,}"}) {
    EXPECT_THAT(JsonFields::Parse(text, "topic colon3r/Control field attrs_json",
                                  StatusCode::kInvalidArgument)
                    .status(),
                StatusIs(StatusCode::kInvalidArgument, HasSubstr("colon3r/Control")))
        << text;
  }
  // A JsonFields around a non-object fails every read instead of asserting.
  const JsonFields wrapped(nlohmann::json::array(), "x", StatusCode::kInvalidArgument);
  EXPECT_FALSE(wrapped.Has("a"));
  EXPECT_THAT(wrapped.Int("a").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected a JSON object")));
}

}  // namespace
}  // namespace colon3r
