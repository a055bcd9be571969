#include "colon3r/tensor/tensor_io.hpp"

#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

TEST(TensorIo, RoundTripsAtTensorsOfEveryDtype) {
  TempDir dir;
  colon3r::ManualSeedCpu(3);
  const at::Tensor base = at::randn({3, 4, 5}, at::kDouble);
  std::vector<std::pair<std::string, at::Tensor>> tensors;
  for (at::ScalarType type : {at::kDouble, at::kFloat, at::kHalf, at::kBFloat16}) {
    tensors.emplace_back(std::string("float.") + c10::toString(type), base.to(type));
  }
  tensors.emplace_back("long", at::arange(-6, 6, at::kLong).reshape({3, 4}));
  tensors.emplace_back("int", at::arange(0, 10, at::kInt));
  tensors.emplace_back("byte", at::arange(0, 256, at::kLong).to(at::kByte));
  tensors.emplace_back("bool", base.gt(0));
  tensors.emplace_back("strided", base.transpose(0, 2));  // written contiguous
  const std::string path = dir.File("t.safetensors");
  ASSERT_OK(WriteSafetensorsFile(path, tensors, {{"step", "12"}}));
  ASSERT_OK_AND_ASSIGN(auto read, ReadSafetensorsFile(path));
  ASSERT_EQ(read.size(), tensors.size());
  for (const auto& [name, tensor] : tensors) {
    ASSERT_TRUE(read.count(name)) << name;
    EXPECT_EQ(read[name].scalar_type(), tensor.scalar_type()) << name;
    EXPECT_TRUE(at::equal(read[name], tensor.contiguous())) << name;
  }
  ASSERT_OK_AND_ASSIGN(auto as_f64, ReadSafetensorsFile(path, DType::kF64));
  EXPECT_TRUE(at::allclose(as_f64["float.BFloat16"], base, 1e-2, 1e-2));
  EXPECT_EQ(as_f64["long"].scalar_type(), at::kDouble);
}

TEST(TensorIo, ReadsTheVggtTinyWeightsByOfficialKeyNames) {
  const std::string path = colon3r::testing::FixturesDir() + "/vggt-tiny/tiny_weights.safetensors";
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(path));
  ASSERT_OK_AND_ASSIGN(at::Tensor camera_token, ReadTensor(file, "aggregator.camera_token", DType::kF64));
  EXPECT_EQ(camera_token.dim(), 4);
  EXPECT_EQ(camera_token.size(-1), 64);  // aggregator dim of the tiny config
  EXPECT_EQ(camera_token.scalar_type(), at::kDouble);
  EXPECT_THAT(ReadTensor(file, "aggregator.camera_token", std::nullopt, 2).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("aggregator.camera_token"), HasSubstr("expected rank 2"))));
}

TEST(TensorIo, RefusesTypesSafetensorsCannotHold) {
  TempDir dir;
  EXPECT_THAT(WriteSafetensorsFile(dir.File("c.safetensors"),
                                   {{"z", at::zeros({2}, at::kComplexFloat)}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("tensor 'z'")));
}

TEST(TorchCompat, ReportsTheLinkedVersion) {
  EXPECT_EQ(TorchVersionString().rfind(std::to_string(TORCH_VERSION_MAJOR) + ".", 0), 0u);
}

}  // namespace
}  // namespace colon3r
