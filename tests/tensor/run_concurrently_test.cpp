// RunConcurrently: every branch runs, on the CPU in order; on CUDA (the device tool) the branches'
// kernels on their streams give what the serial order gives, and the join orders the current
// stream's later work after them. ForkedWork: in place on the CPU; on CUDA after the current
// stream's work so far, its host wait and its join.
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

TEST(ForkedWork, RunsInPlaceOnTheCpuAndReturnsItsError) {
  int runs = 0;
  auto work = ForkedWork::Launch(at::Device(at::kCPU), [&] {
    ++runs;
    return OkStatus();
  });
  ASSERT_TRUE(work.ok());
  EXPECT_EQ(runs, 1);  // before Launch returned
  EXPECT_FALSE(work->forked());
  EXPECT_TRUE(work->Join().ok());
  EXPECT_TRUE(work->Wait().ok());
  const auto failed = ForkedWork::Launch(at::Device(at::kCPU),
                                         [] { return InvalidArgumentError("teacher: no window"); });
  ASSERT_FALSE(failed.ok());
  EXPECT_EQ(failed.status().message(), "teacher: no window");
}

TEST(ForkedWork, CudaRunsAfterTheCurrentStreamsWorkAndJoinOrdersWhatFollows) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  const at::Tensor x = at::rand({2048, 2048}, at::TensorOptions().device(cuda));
  const at::Tensor y = at::matmul(x, x);  // queued on the current stream, likely still running
  at::Tensor z, host;
  void* current = CurrentCudaStream();
  void* fork = nullptr;
  auto work = ForkedWork::Launch(cuda, [&] {
    fork = CurrentCudaStream();
    z = at::matmul(y, x) * 2.0;  // reads y: the fork stream waited for it
    host = at::empty(z.sizes(), z.options().device(at::kCPU).pinned_memory(true));
    host.copy_(z, /*non_blocking=*/true);
    return OkStatus();
  });
  ASSERT_TRUE(work.ok()) << work.status().message();
  EXPECT_TRUE(work->forked());
  EXPECT_NE(fork, current);
  EXPECT_EQ(CurrentCudaStream(), current);  // restored
  const at::Tensor beside = at::matmul(x, x.t());  // the current stream's own, meanwhile
  ASSERT_TRUE(work->Wait().ok());  // the host: the copy is complete
  const at::Tensor expected = at::matmul(at::matmul(x, x), x) * 2.0;
  // (allclose: cuBLAS on another stream may pick another workspace, so another reduction order.)
  EXPECT_TRUE(at::allclose(host, expected.cpu(), 1e-5, 1e-3));
  ASSERT_TRUE(work->Join().ok());  // the current stream: after z
  const at::Tensor after = z + 1.0;
  EXPECT_TRUE(at::allclose(after, expected + 1.0, 1e-5, 1e-3));
  EXPECT_TRUE(at::allclose(beside, at::matmul(x, x.t()), 1e-5, 1e-3));
}

}  // namespace
}  // namespace colon3r
