// UploadAsync: a host tensor's values on the device without a wait for the device (the census
// counts no sync), even while queued work would make a blocking copy wait; on the CPU it is
// t.to(). InLayoutOf: one tensor in another's layout.
#include "colon3r/tensor/upload.hpp"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "colon3r/tensor/layout.hpp"
#include "colon3r/tensor/op_census.hpp"
#include "colon3r/tensor/torch_compat.hpp"

namespace colon3r {
namespace {

TEST(UploadAsync, OnTheCpuIsTheTensorItself) {
  const at::Tensor t = at::arange(6, at::kLong);
  const at::Tensor u = UploadAsync(t, at::Device(at::kCPU));
  EXPECT_TRUE(u.is_same(t));
  EXPECT_FALSE(UploadAsync(at::Tensor(), at::Device(at::kCPU)).defined());
}

TEST(UploadAsync, CudaCopiesWithoutWaitingAndKeepsTheValues) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  at::Tensor busy = at::rand({2048, 2048}, at::TensorOptions().device(cuda));
  const at::Tensor host = at::rand({3, 64, 64});
  const at::Tensor index = at::arange(7, at::kLong);
  at::Tensor up, up_index;
  int64_t syncs = 0;
  {
    for (int i = 0; i < 20; ++i) busy = at::mm(busy, busy).tanh();  // queued work
    OpCensus census;
    up = UploadAsync(host, cuda);
    up_index = UploadAsync(index, cuda);
    syncs = census.counts().syncs;
  }
  EXPECT_EQ(syncs, 0);
  ASSERT_TRUE(up.is_cuda());
  EXPECT_EQ(up.scalar_type(), at::kFloat);
  EXPECT_TRUE(at::equal(up.cpu(), host));
  EXPECT_TRUE(at::equal(up_index.cpu(), index));
  // The staging block is the allocator's until the copy ran: uploads in a row stay distinct.
  std::vector<at::Tensor> ups;
  for (int i = 0; i < 8; ++i) ups.push_back(UploadAsync(at::full({1024}, i), cuda));
  for (int i = 0; i < 8; ++i) EXPECT_EQ(ups[i].max().item<float>(), static_cast<float>(i)) << i;
}

// InLayoutOf (layout.hpp): a gradient laid out as its channels-last weight, the same values; a
// tensor already in the layout is itself.
TEST(InLayoutOf, CopiesIntoTheOtherLayoutOnlyWhenTheStridesDiffer) {
  const at::Tensor weight = at::rand({4, 3, 5, 5}).contiguous(at::MemoryFormat::ChannelsLast);
  const at::Tensor grad = at::rand({4, 3, 5, 5});
  const at::Tensor laid = InLayoutOf(grad, weight);
  EXPECT_EQ(laid.strides(), weight.strides());
  EXPECT_TRUE(at::equal(laid, grad));
  EXPECT_TRUE(InLayoutOf(laid, weight).is_same(laid));
  EXPECT_TRUE(InLayoutOf(grad, grad.clone()).is_same(grad));
  EXPECT_EQ(InLayoutOf(grad.to(at::kDouble), weight).scalar_type(), at::kDouble);
}

}  // namespace
}  // namespace colon3r
