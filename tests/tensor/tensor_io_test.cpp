#include "colon3r/tensor/tensor_io.hpp"

#include <gtest/gtest.h>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {
TEST(TensorIo, Placeholder) { EXPECT_OK(ToScalarType(DType::kF32)); }
}  // namespace
}  // namespace colon3r
