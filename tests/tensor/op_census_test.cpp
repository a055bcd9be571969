// OpCensus: what a known stretch of operators counts as, nested operators kept out of the top
// level, a backward pass's nodes and operators counted, views read as no bytes; on a GPU, every
// wait for the device counted once.
#include "colon3r/tensor/op_census.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <ATen/ATen.h>
#include <ATen/record_function.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/autograd.h>

#include <stdexcept>
#include <string>

namespace colon3r {
namespace {

TEST(OpCensus, CountsTopLevelOperatorsTheirInputBytesAndDeviceReads) {
  const at::Tensor a = at::ones({1000}), b = at::ones({1000});  // 4000 bytes each
  OpCounts counts;
  {
    OpCensus census;
    const at::Tensor c = at::add(a, b);         // reads 8000 bytes
    const at::Tensor d = at::mul(c, 2.0);       // 4000 (the scalar is no tensor)
    const at::Tensor v = d.view({10, 100});     // a view: no bytes
    const double s = v.sum().item<double>();    // sum reads 4000; item on the CPU: no device read
    EXPECT_DOUBLE_EQ(s, 4000.0);
    counts = census.counts();
  }
  EXPECT_EQ(counts.by_name.at("aten::add"), 1);
  EXPECT_EQ(counts.by_name.at("aten::mul"), 1);
  EXPECT_EQ(counts.by_name.at("aten::view"), 1);
  EXPECT_EQ(counts.by_name.at("aten::sum"), 1);
  EXPECT_GE(counts.top_level, 5);  // add, mul, view, sum, item
  EXPECT_GE(counts.all, counts.top_level);
  EXPECT_EQ(counts.syncs, 0);  // CPU tensors: nothing waits for a device
  // add 8000 + mul 4000 + sum 4000 + item's 4-byte scalar; the view's 4000 not counted.
  EXPECT_GE(counts.input_bytes, 16000);
  EXPECT_LT(counts.input_bytes, 20000);
  const auto top = counts.Top(2);
  ASSERT_EQ(top.size(), 2u);
  EXPECT_GE(top[0].second, top[1].second);
}

TEST(OpCensus, CountsTheBackwardsNodesAndNestedOperatorsApart) {
  const at::Tensor w = at::ones({64, 64}).set_requires_grad(true);
  const at::Tensor x = at::ones({8, 64});
  OpCounts forward, total;
  {
    OpCensus census;
    const at::Tensor loss = at::linear(x, w).relu().sum();
    forward = census.counts();
    torch::autograd::backward({loss});
    total = census.counts();
  }
  EXPECT_EQ(forward.backward_nodes, 0);
  // linear dispatches matmul / t inside it: more operators than top-level ones.
  EXPECT_GT(forward.all, forward.top_level);
  EXPECT_EQ(forward.by_name.count("aten::t"), 0u);  // nested in linear
  const OpCounts backward = total - forward;
  EXPECT_GE(backward.backward_nodes, 3);  // sum, relu, linear's matmul (and more)
  EXPECT_GT(backward.top_level, 0);       // the operators those nodes ran
  for (const auto& [name, count] : backward.by_name) {  // the engine's wrappers are no operators
    EXPECT_EQ(name.find("autograd::engine"), std::string::npos) << name;
  }
  ASSERT_TRUE(w.grad().defined());
}

TEST(OpCensus, CountsOperatorsAndNodesByTheInnermostNamedRange) {
  const at::Tensor w = at::ones({8}).set_requires_grad(true);
  OpCounts c;
  {
    OpCensus census;
    (void)at::ones({2}).add(1.0);  // ones, add
    at::Tensor loss;
    {
      RECORD_USER_SCOPE("test::outer");
      loss = (w * 2.0).sum();  // mul, sum
      {
        RECORD_USER_SCOPE("test::inner");
        loss = loss.exp();
      }
    }
    {
      RECORD_USER_SCOPE("test::backward");
      torch::autograd::backward({loss});
    }
    c = census.counts();
  }
  EXPECT_EQ(c.ops_by_range.at("(no range)"), 2);
  EXPECT_EQ(c.ops_by_range.at("test::outer"), 2);
  EXPECT_EQ(c.ops_by_range.at("test::inner"), 1);
  EXPECT_GE(c.nodes_by_range.at("test::backward"), 3);  // exp, sum, mul (CPU: this thread)
  int64_t ops = 0;
  for (const auto& [range, n] : c.ops_by_range) ops += n;
  EXPECT_EQ(ops, c.top_level);
}

TEST(OpCensus, OneAtATimeAndNoCountingAfterwards) {
  {
    OpCensus census;
    EXPECT_THROW(OpCensus second, std::logic_error);
  }
  OpCensus again;  // the first one's end freed the slot
  (void)at::ones({3}).add(1.0);
  EXPECT_GE(again.counts().top_level, 2);
}

TEST(OpCensus, EagerOpHostMicrosNeedsCuda) {
  if (at::hasCUDA()) {
    EXPECT_GT(EagerOpHostMicros(200, 2), 0.0);
  } else {
    EXPECT_LT(EagerOpHostMicros(), 0.0);
  }
}

// What waits for the device counts once however deep it nests: item(), .cpu() (aten::to >
// _to_copy > copy_), a blocking upload; a device-only operator and a non_blocking upload from
// pinned memory do not.
TEST(OpCensus, CudaCountsEveryWaitForTheDeviceOnce) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Tensor x = at::rand({64}, at::TensorOptions().device(at::kCUDA));
  const at::Tensor pinned = at::ones({64}).pin_memory();
  const auto syncs_of = [](const auto& work) {
    OpCensus census;
    work();
    return census.counts().syncs;
  };
  EXPECT_EQ(syncs_of([&] { (void)(x * 2).sum(); }), 0);
  EXPECT_EQ(syncs_of([&] { (void)x.sum().item<double>(); }), 1);
  EXPECT_EQ(syncs_of([&] { (void)x.cpu(); }), 1);
  EXPECT_EQ(syncs_of([&] { (void)x.to(at::kCPU, at::kDouble); }), 1);
  EXPECT_EQ(syncs_of([&] { (void)at::tensor({1, 2, 3}, at::kLong).to(x.device()); }), 1);
  EXPECT_EQ(syncs_of([&] { (void)pinned.to(x.device(), /*non_blocking=*/true); }), 0);
  EXPECT_EQ(syncs_of([&] { (void)x.index({x > 0.5}); }), 1);  // boolean indexing: nonzero
  EXPECT_EQ(syncs_of([&] { (void)x.masked_select(x > 0.5); }), 1);
  {
    OpCensus census;
    (void)x.cpu();
    (void)x.sum().item<double>();
    const OpCounts c = census.counts();
    EXPECT_EQ(c.syncs_by_name.at("aten::to > aten::copy_"), 1);
    EXPECT_EQ(c.syncs_by_name.count("aten::item"), 1u);  // item() waits, not what it nests
    EXPECT_EQ(c.syncs_by_name.size(), 2u);
  }
  EXPECT_EQ(syncs_of([&] {
              (void)x.cpu();
              (void)x.max().item<float>();
            }),
            2);
}

}  // namespace
}  // namespace colon3r
