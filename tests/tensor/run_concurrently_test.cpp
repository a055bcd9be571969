// RunConcurrently: every branch runs, on the CPU in order; on CUDA (the device tool) the branches'
// kernels on their streams give what the serial order gives, and the join orders the current
// stream's later work after them.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <functional>
#include <stdexcept>
#include <vector>

#include "colon3r/tensor/torch_compat.hpp"

namespace colon3r {
namespace {

TEST(RunConcurrently, RunsEveryBranchInOrderOnTheCpu) {
  std::vector<int> order;
  RunConcurrently(at::Device(at::kCPU), {[&] { order.push_back(0); }, [&] { order.push_back(1); },
                                         [&] { order.push_back(2); }});
  EXPECT_EQ(order, (std::vector<int>{0, 1, 2}));
  RunConcurrently(at::Device(at::kCPU), {});
  EXPECT_THROW(RunConcurrently(at::Device(at::kCPU), {[] { throw std::runtime_error("x"); }}),
               std::runtime_error);
}

TEST(RunConcurrently, CudaBranchesEqualTheSerialOrder) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  const at::Tensor x = at::rand({2048, 2048}, at::TensorOptions().device(cuda));
  at::Tensor a, b, c;
  RunConcurrently(cuda, {[&] { a = at::matmul(x, x); }, [&] { b = (x * 3.0).exp(); },
                         [&] { c = at::matmul(x.t(), x).relu(); }});
  const at::Tensor after = a + b + c;  // on the current stream, after the join
  EXPECT_TRUE(at::equal(a, at::matmul(x, x)));
  EXPECT_TRUE(at::equal(b, (x * 3.0).exp()));
  EXPECT_TRUE(at::equal(c, at::matmul(x.t(), x).relu()));
  EXPECT_TRUE(at::allclose(after, at::matmul(x, x) + (x * 3.0).exp() + at::matmul(x.t(), x).relu()));
}

}  // namespace
}  // namespace colon3r
