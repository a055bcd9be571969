#include "colon3r/core/safetensors.hpp"

#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "colon3r/core/file_util.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::IsOk;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

std::string FixturePath(const std::string& name) {
  return colon3r::testing::FixturesDir() + "/vggt-tiny/" + name;
}

// Builds a file by hand: header JSON text + raw data.
std::string RawFile(const std::string& header, const std::string& data) {
  std::string out(8, '\0');
  const uint64_t n = header.size();
  std::memcpy(out.data(), &n, 8);
  return out + header + data;
}

void WriteRaw(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

TEST(Safetensors, ReadsEveryTensorOfTheVggtTinyFixtureAsItsHeaderSays) {
  const std::string path = FixturePath("tiny_weights.safetensors");
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(path));
  EXPECT_EQ(file.size(), 347u);

  // An independent read of the header.
  std::ifstream in(path, std::ios::binary);
  uint64_t n = 0;
  in.read(reinterpret_cast<char*>(&n), 8);
  std::string text(n, '\0');
  in.read(text.data(), static_cast<std::streamsize>(n));
  const nlohmann::json header = nlohmann::json::parse(text);
  size_t checked = 0;
  double checksum = 0;
  for (auto it = header.begin(); it != header.end(); ++it) {
    if (it.key() == "__metadata__") {
      ASSERT_TRUE(file.metadata().count("config"));
      EXPECT_EQ(file.metadata().at("config"), it.value()["config"].get<std::string>());
      continue;
    }
    ASSERT_OK_AND_ASSIGN(TensorView view, file.Get(it.key()));
    EXPECT_STREQ(DTypeName(view.info->dtype), it.value()["dtype"].get<std::string>().c_str());
    EXPECT_EQ(view.info->shape, it.value()["shape"].get<std::vector<int64_t>>()) << it.key();
    std::vector<float> values(static_cast<size_t>(view.info->numel()));
    ASSERT_OK(ConvertTensor(view, DType::kF32, values.data()));
    for (float v : values) {
      ASSERT_TRUE(std::isfinite(v)) << it.key();
      checksum += std::abs(v);
    }
    ++checked;
  }
  EXPECT_EQ(checked, 347u);
  EXPECT_GT(checksum, 0.0);
  ASSERT_OK_AND_ASSIGN(TensorView pos, file.Get("aggregator.patch_embed.pos_embed"));
  EXPECT_EQ(pos.info->dtype, DType::kF32);
}

TEST(Safetensors, RoundTripsEveryDtypeWithMetadata) {
  TempDir dir;
  const std::vector<double> f64 = {1.5, -2.25, 1e-300, 3.141592653589793, 0, -0.0};
  const std::vector<float> f32 = {1.5f, -2.25f, 1e-30f, 3.4e38f};
  const std::vector<uint16_t> f16 = {FloatToHalf(1.0f), FloatToHalf(-0.5f), FloatToHalf(65504.f)};
  const std::vector<uint16_t> bf16 = {FloatToBFloat16(1.0f), FloatToBFloat16(-3.0e38f)};
  const std::vector<int64_t> i64 = {std::numeric_limits<int64_t>::min(), -1, 0, 1LL << 62};
  const std::vector<int32_t> i32 = {-7, 0, 2147483647, 5, 6, 7};
  const std::vector<uint8_t> u8 = {0, 1, 255, 128};
  const std::vector<uint8_t> boolean = {1, 0, 0, 1, 1};
  const std::vector<TensorToWrite> tensors = {
      {"a.f64", DType::kF64, {2, 3}, f64.data()},   {"b.f32", DType::kF32, {4}, f32.data()},
      {"c.f16", DType::kF16, {3, 1}, f16.data()},   {"d.bf16", DType::kBF16, {2}, bf16.data()},
      {"e.i64", DType::kI64, {2, 2}, i64.data()},   {"f.i32", DType::kI32, {1, 2, 3}, i32.data()},
      {"g.u8", DType::kU8, {4}, u8.data()},         {"h.bool", DType::kBool, {5}, boolean.data()},
      {"scalar", DType::kF32, {}, f32.data()},      {"empty", DType::kF64, {0, 4}, nullptr}};
  const std::string path = dir.File("all.safetensors");
  ASSERT_OK(WriteSafetensors(path, tensors, {{"format", "pt"}, {"config", "{\"a\": 1}"}}));

  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(path));
  EXPECT_EQ(file.size(), tensors.size());
  EXPECT_EQ(file.metadata().at("config"), "{\"a\": 1}");
  for (const TensorToWrite& t : tensors) {
    ASSERT_OK_AND_ASSIGN(TensorView view, file.Get(t.name));
    EXPECT_EQ(view.info->dtype, t.dtype) << t.name;
    EXPECT_EQ(view.info->shape, t.shape) << t.name;
    const size_t bytes = static_cast<size_t>(NumElements(t.shape)) * DTypeSize(t.dtype);
    ASSERT_EQ(view.size_bytes(), bytes);
    if (bytes > 0) {
      EXPECT_EQ(std::memcmp(view.data, t.data, bytes), 0) << t.name;
    }
    // Each tensor is aligned to its element size inside the file.
    EXPECT_EQ(reinterpret_cast<uintptr_t>(view.data) % DTypeSize(t.dtype), 0u) << t.name;
  }
}

TEST(Safetensors, ConvertsToARequestedDtype) {
  TempDir dir;
  const std::vector<double> f64 = {1.0, -0.333333333333, 70000.0, 1e-8};
  const std::vector<int32_t> i32 = {3, -4, 300};
  const std::string path = dir.File("c.safetensors");
  ASSERT_OK(WriteSafetensors(path, {{"x", DType::kF64, {4}, f64.data()},
                                    {"n", DType::kI32, {3}, i32.data()}}));
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(path));
  ASSERT_OK_AND_ASSIGN(TensorView x, file.Get("x"));
  std::vector<float> f(4);
  ASSERT_OK(ConvertTensor(x, DType::kF32, f.data()));
  EXPECT_FLOAT_EQ(f[1], -0.333333333333f);
  std::vector<uint16_t> h(4);
  ASSERT_OK(ConvertTensor(x, DType::kF16, h.data()));
  EXPECT_EQ(h[0], 0x3c00);
  EXPECT_TRUE(std::isinf(HalfToFloat(h[2])));  // 70000 overflows half
  EXPECT_NEAR(HalfToFloat(h[1]), -0.333333, 2e-4);
  std::vector<int64_t> wide(4);
  EXPECT_THAT(ConvertTensor(x, DType::kI64, wide.data()),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("tensor 'x'")));
  ASSERT_OK_AND_ASSIGN(TensorView n, file.Get("n"));
  std::vector<double> d(3);
  ASSERT_OK(ConvertTensor(n, DType::kF64, d.data()));
  EXPECT_EQ(d[2], 300.0);
  std::vector<uint8_t> u(3);
  EXPECT_THAT(ConvertTensor(n, DType::kU8, u.data()),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("does not fit U8")));
}

TEST(Safetensors, HalfAndBFloat16ConversionsRoundToNearestEven) {
  EXPECT_EQ(FloatToHalf(1.0f), 0x3c00);
  EXPECT_EQ(FloatToHalf(-2.0f), 0xc000);
  EXPECT_EQ(FloatToHalf(65504.0f), 0x7bff);
  EXPECT_EQ(FloatToHalf(5.960464477539063e-08f), 0x0001);  // smallest subnormal
  EXPECT_EQ(FloatToHalf(1.0f + 1.0f / 2048), 0x3c00);       // tie -> even (down)
  EXPECT_EQ(FloatToHalf(1.0f + 3.0f / 2048), 0x3c02);       // tie -> even (up)
  EXPECT_TRUE(std::isnan(HalfToFloat(FloatToHalf(NAN))));
  EXPECT_FLOAT_EQ(HalfToFloat(0x0001), 5.960464477539063e-08f);
  EXPECT_FLOAT_EQ(HalfToFloat(0x7bff), 65504.0f);
  for (uint32_t h = 0; h < 0x7c00; h += 7) {  // every finite positive half survives a round trip
    EXPECT_EQ(FloatToHalf(HalfToFloat(static_cast<uint16_t>(h))), h);
  }
  EXPECT_EQ(FloatToBFloat16(1.0f), 0x3f80);
  EXPECT_EQ(FloatToBFloat16(1.0f + 1.0f / 256), 0x3f80);  // tie -> even
  EXPECT_EQ(FloatToBFloat16(1.0f + 3.0f / 256), 0x3f82);
  EXPECT_FLOAT_EQ(BFloat16ToFloat(0xc040), -3.0f);
}

class BrokenFile : public ::testing::Test {
 protected:
  Status OpenRaw(const std::string& bytes) {
    path_ = dir_.File("broken.safetensors");
    WriteRaw(path_, bytes);
    return SafetensorsFile::Open(path_).status();
  }
  TempDir dir_;
  std::string path_;
};

TEST_F(BrokenFile, MissingFileIsNotFound) {
  EXPECT_THAT(SafetensorsFile::Open(dir_.File("nope.safetensors")).status(),
              StatusIs(StatusCode::kNotFound, HasSubstr("nope.safetensors")));
}

TEST_F(BrokenFile, ShorterThanTheLengthPrefix) {
  EXPECT_THAT(OpenRaw("abc"), StatusIs(StatusCode::kDataLoss,
                                       AllOf(HasSubstr("broken.safetensors"), HasSubstr("truncated"))));
}

TEST_F(BrokenFile, HeaderLongerThanTheFile) {
  std::string bytes = RawFile(R"({"x":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})", "abcd");
  bytes.resize(20);
  EXPECT_THAT(OpenRaw(bytes), StatusIs(StatusCode::kDataLoss, HasSubstr("header length")));
}

TEST_F(BrokenFile, HeaderIsNotJson) {
  EXPECT_THAT(OpenRaw(RawFile("{\"x\": [1,", "")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("not valid JSON")));
}

TEST_F(BrokenFile, UnknownDtypeNamesTheTensor) {
  EXPECT_THAT(OpenRaw(RawFile(R"({"w":{"dtype":"F8","shape":[1],"data_offsets":[0,1]}})", "a")),
              StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("tensor 'w'"), HasSubstr("F8"))));
}

TEST_F(BrokenFile, OffsetsThatDisagreeWithTheShape) {
  EXPECT_THAT(
      OpenRaw(RawFile(R"({"w":{"dtype":"F32","shape":[2,3],"data_offsets":[0,12]}})",
                      std::string(12, 'a'))),
      StatusIs(StatusCode::kDataLoss,
               AllOf(HasSubstr("tensor 'w'"), HasSubstr("12 bytes"), HasSubstr("needs 24"))));
}

TEST_F(BrokenFile, TruncatedDataNamesTheTensor) {
  const std::string header = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                             R"("b":{"dtype":"F64","shape":[2],"data_offsets":[8,24]}})";
  EXPECT_THAT(OpenRaw(RawFile(header, std::string(20, 'a'))),
              StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("tensor 'b'"), HasSubstr("truncated"))));
}

// Hostile headers (issue: every parser bounded and total): a shape whose byte size wraps around
// 64 bits to the span it claims, one far beyond the file, and a tensor named twice (JSON keeps
// the last of duplicate keys) are refused, not read.
TEST_F(BrokenFile, ShapeWhoseByteSizeOverflowsIsRefused) {
  // 2^62 x 4 bytes = 2^64 = 0 (mod 2^64): would match data_offsets [0, 0].
  EXPECT_THAT(
      OpenRaw(RawFile(R"({"a":{"dtype":"F32","shape":[4611686018427387904],"data_offsets":[0,0]}})",
                      "")),
      StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("tensor 'a'"), HasSubstr("needs more bytes"))));
  EXPECT_THAT(
      OpenRaw(RawFile(R"({"a":{"dtype":"U8","shape":[4294967296,4294967296,0],"data_offsets":[0,0]}})",
                      "")),
      StatusIs(StatusCode::kDataLoss, HasSubstr("needs more bytes")));
  EXPECT_THAT(OpenRaw(RawFile(R"({"a":{"dtype":"U8","shape":[100000],"data_offsets":[0,0]}})",
                              "")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("needs more bytes")));
  ASSERT_OK(OpenRaw(RawFile(R"({"a":{"dtype":"U8","shape":[100000,0],"data_offsets":[0,0]}})", "")));
}

TEST_F(BrokenFile, TensorNamedTwiceIsRefused) {
  const std::string header = R"({"a":{"dtype":"U8","shape":[2],"data_offsets":[0,2]},)"
                             R"("a":{"dtype":"U8","shape":[2],"data_offsets":[2,4]}})";
  EXPECT_THAT(OpenRaw(RawFile(header, "abcd")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("names tensor 'a' twice")));
}

TEST_F(BrokenFile, OverlappingTensors) {
  const std::string header = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                             R"("b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})";
  EXPECT_THAT(OpenRaw(RawFile(header, std::string(12, 'a'))),
              StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("tensor 'b'"), HasSubstr("overlap"))));
}

TEST_F(BrokenFile, TrailingBytesAfterTheLastTensor) {
  EXPECT_THAT(
      OpenRaw(RawFile(R"({"a":{"dtype":"U8","shape":[2],"data_offsets":[0,2]}})", "abcdef")),
      StatusIs(StatusCode::kDataLoss, HasSubstr("cover 2")));
}

TEST_F(BrokenFile, NonStringMetadata) {
  EXPECT_THAT(OpenRaw(RawFile(R"({"__metadata__":{"step":3}})", "")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("__metadata__['step']")));
}

TEST_F(BrokenFile, NegativeShape) {
  EXPECT_THAT(OpenRaw(RawFile(R"({"a":{"dtype":"U8","shape":[-1],"data_offsets":[0,0]}})", "")),
              StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("tensor 'a'"), HasSubstr("shape"))));
}

TEST_F(BrokenFile, MissingTensorIsNotFoundNamingIt) {
  ASSERT_OK(OpenRaw(RawFile(R"({"a":{"dtype":"U8","shape":[2],"data_offsets":[0,2]}})", "ab")));
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(path_));
  EXPECT_THAT(file.Get("depth").status(),
              StatusIs(StatusCode::kNotFound, AllOf(HasSubstr("'depth'"), HasSubstr(path_))));
}

TEST(SafetensorsWrite, RejectsDuplicateNamesAndKeepsThePreviousFile) {
  TempDir dir;
  const std::string path = dir.File("keep.safetensors");
  const std::vector<float> v = {1, 2};
  ASSERT_OK(WriteSafetensors(path, {{"a", DType::kF32, {2}, v.data()}}));
  EXPECT_THAT(WriteSafetensors(path, {{"b", DType::kF32, {2}, v.data()},
                                      {"b", DType::kF32, {1}, v.data()}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("'b' given twice")));
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(path));
  EXPECT_TRUE(file.Contains("a"));
}

TEST(RemoveTree, RemovesNestedFilesAndLinksWithoutFollowingThem) {
  TempDir dir;
  const std::filesystem::path root = std::filesystem::path(dir.path()) / "tree";
  const std::filesystem::path keep = std::filesystem::path(dir.path()) / "keep.txt";
  std::filesystem::create_directories(root / "a" / "b");
  ASSERT_OK(WriteFileAtomically((root / "a" / "b" / "f.txt").string(), "x"));
  ASSERT_OK(WriteFileAtomically(keep.string(), "kept"));
  std::filesystem::create_symlink(keep, root / "link");
  ASSERT_OK(RemoveTree(root.string()));
  EXPECT_FALSE(std::filesystem::exists(root));
  EXPECT_TRUE(std::filesystem::exists(keep));  // the link's target survives
  EXPECT_OK(RemoveTree(root.string()));         // missing: nothing to do
}

TEST(AtomicFile, FailedProducerLeavesTheOldContentAndNoTemporary) {
  TempDir dir;
  const std::string path = dir.File("ckpt.bin");
  ASSERT_OK(WriteFileAtomically(path, std::string_view("old")));
  const Status failed = WriteFileAtomically(path, [](FileWriter& w) -> Status {
    RETURN_IF_ERROR(w.Write(std::string_view("partial new content")));
    return InternalError("killed halfway");
  });
  EXPECT_THAT(failed, StatusIs(StatusCode::kInternal, HasSubstr("killed halfway")));
  ASSERT_OK_AND_ASSIGN(std::string content, ReadFileToString(path));
  EXPECT_EQ(content, "old");
  size_t files = 0;
  for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator(dir.path())) ++files;
  EXPECT_EQ(files, 1u);
}

}  // namespace
}  // namespace colon3r
