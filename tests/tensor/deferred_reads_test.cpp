// DeferredReads (deferred_reads.hpp): the values item() would give, written at Read() in the
// order added, as of the time each was added; on CUDA all of them in one device read.
#include "colon3r/tensor/deferred_reads.hpp"

#include <ATen/ATen.h>
#include <c10/util/Exception.h>
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "colon3r/tensor/op_census.hpp"
#include "colon3r/tensor/torch_compat.hpp"

namespace colon3r {
namespace {

void ExpectValuesOfItem(const at::Device& device) {
  const at::Tensor f = at::tensor({1.5f, -2.25f, 4.0f}, at::TensorOptions(at::kFloat).device(device));
  const at::Tensor d = at::tensor({0.1, 0.2}, at::TensorOptions(at::kDouble).device(device));
  DeferredReads reads;
  double set = -1, add = 10, root = 0, a = 0, b = 0;
  reads.Set(&set, f[1]);
  reads.Add(&add, f.sum());
  reads.Add(&add, d[0]);
  reads.Sqrt(&root, f[2], 3.0);
  reads.Sqrts({&a, &b}, d);
  EXPECT_EQ(reads.size(), 6u);
  EXPECT_EQ(set, -1);  // nothing written before Read
  d.mul_(100);         // after the adds: not seen
  reads.Read();
  EXPECT_EQ(reads.size(), 0u);
  EXPECT_EQ(set, -2.25);
  EXPECT_EQ(add, 10 + static_cast<double>(f.sum().item<float>()) + 0.1);
  EXPECT_EQ(root, 3.0 * 2.0);
  EXPECT_EQ(a, std::sqrt(0.1));
  EXPECT_EQ(b, std::sqrt(0.2));
  reads.Read();  // nothing pending: no change
  EXPECT_EQ(set, -2.25);
}

TEST(DeferredReads, WritesTheValuesOfItemAtRead) { ExpectValuesOfItem(at::kCPU); }

TEST(DeferredReads, SetsEachElementThenRunsTheWorkOnTheValues) {
  DeferredReads reads;
  double a = 0, b = 0, c = -1;
  std::vector<std::string> log;
  reads.Sets({&a, &b}, at::tensor({1.5, -2.0}));
  reads.Then([&] { log.push_back("first " + std::to_string(a + b)); });
  reads.Set(&c, at::tensor(4.0));
  reads.Then([&] {
    log.push_back("second " + std::to_string(c));
    reads.Set(&c, at::tensor(9.0));  // queued for the next Read
  });
  EXPECT_TRUE(log.empty());
  reads.Read();
  ASSERT_EQ(log.size(), 2u);
  EXPECT_EQ(log[0], "first " + std::to_string(-0.5));
  EXPECT_EQ(log[1], "second " + std::to_string(4.0));
  EXPECT_EQ(reads.size(), 1u);
  reads.Read();
  EXPECT_EQ(c, 9.0);
  EXPECT_EQ(log.size(), 2u);  // each callback runs once
  reads.Then([&] { log.push_back("dropped"); });
  reads.Clear();
  reads.Read();
  EXPECT_EQ(log.size(), 2u);
}

TEST(DeferredReads, RefusesATensorOfAnotherSize) {
  DeferredReads reads;
  double x = 0, y = 0;
  EXPECT_THROW(reads.Set(&x, at::zeros({2})), c10::Error);
  EXPECT_THROW(reads.Sqrts({&x, &y}, at::zeros({3})), c10::Error);
  EXPECT_EQ(reads.size(), 0u);
}

TEST(DeferredReads, CudaValuesInOneDeviceRead) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  ExpectValuesOfItem(at::Device(at::kCUDA));
  const at::Tensor t = at::rand({16}, at::TensorOptions(at::kFloat).device(at::kCUDA));
  DeferredReads reads;
  double v[16];
  for (int i = 0; i < 16; ++i) reads.Set(&v[i], t[i] * 2);
  double host_value = 0;
  reads.Set(&host_value, at::tensor(7.0));  // a host value among them: no extra read
  OpCensus census;
  reads.Read();
  EXPECT_EQ(census.counts().syncs, 1);
  EXPECT_EQ(host_value, 7.0);
  const at::Tensor host = t.cpu();
  for (int i = 0; i < 16; ++i) EXPECT_EQ(v[i], 2.0 * host[i].item<float>());
}

}  // namespace
}  // namespace colon3r
