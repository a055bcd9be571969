// RowNanMedians (medians.hpp) against LibTorch's own medians: value for value on rows with NaN,
// ties, odd and even counts, a row of NaN only; the gradient reaches the chosen entry only.
#include "colon3r/tensor/medians.hpp"

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>

#include <cmath>

namespace colon3r {
namespace {

TEST(RowNanMedians, EqualsNanmedianAndTheMedianOfEachRowsSelection) {
  at::Generator g = at::detail::createCPUGenerator(3);
  for (const at::ScalarType dtype : {at::kFloat, at::kDouble}) {
    for (const int64_t n : {1, 2, 7, 64, 1001}) {
      at::Tensor v = at::rand({6, n}, g, dtype);
      v.select(0, 1).copy_(at::floor(v.select(0, 1) * 3));  // ties
      v.select(0, 2).masked_fill_(at::rand({n}, g, dtype) < 0.4, NAN);
      v.select(0, 3).fill_(NAN);  // nothing to take the median of
      v.select(0, 4).masked_fill_(at::arange(n) % 2 == 0, NAN);
      const at::Tensor ours = RowNanMedians(v);
      ASSERT_EQ(ours.sizes(), at::IntArrayRef({6}));
      EXPECT_EQ(ours.scalar_type(), dtype);
      const at::Tensor theirs = std::get<0>(at::nanmedian(v, 1));
      for (int64_t r = 0; r < 6; ++r) {
        const double a = ours[r].item<double>(), b = theirs[r].item<double>();
        if (std::isnan(b)) {
          EXPECT_TRUE(std::isnan(a)) << "row " << r << " n " << n;
          continue;
        }
        EXPECT_EQ(a, b) << "row " << r << " n " << n;
        const at::Tensor row = v[r];
        EXPECT_EQ(a, at::median(row.masked_select(~at::isnan(row))).item<double>());
      }
    }
  }
  EXPECT_TRUE(at::isnan(RowNanMedians(at::empty({2, 0}))).all().item<bool>());
}

TEST(RowNanMedians, TheGradientGoesToTheChosenEntry) {
  const at::Tensor v =
      at::tensor({3.0, NAN, 1.0, 2.0, 5.0, 4.0, NAN, NAN}, at::kDouble).view({2, 4}).requires_grad_();
  const at::Tensor m = RowNanMedians(v);  // rows {3, 1, 2} -> 2; {5, 4} -> lower median 4
  EXPECT_EQ(m[0].item<double>(), 2.0);
  EXPECT_EQ(m[1].item<double>(), 4.0);
  (m * at::tensor({1.0, 10.0}, at::kDouble)).sum().backward();
  const at::Tensor expected =
      at::tensor({0.0, 0.0, 0.0, 1.0, 0.0, 10.0, 0.0, 0.0}, at::kDouble).view({2, 4});
  EXPECT_TRUE(at::equal(v.grad(), expected)) << v.grad();
}

}  // namespace
}  // namespace colon3r
