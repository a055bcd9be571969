#include "colon3r/training/ema.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::training {
namespace {

using ::colon3r::testing::IsOk;
using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

// A teacher / student pair of parameter lists: several shapes (lengths that are not multiples of
// any SIMD width, a 0-dim tensor) and one non-contiguous teacher tensor.
struct Pair {
  model::NamedTensors teacher, student;
};

Pair MakePair(at::ScalarType dtype, uint64_t seed) {
  ManualSeedCpu(seed);
  const at::TensorOptions o = at::TensorOptions().dtype(dtype);
  Pair p;
  p.teacher = {{"aggregator.lora_A", at::randn({37, 5}, o)},
               {"depth_head.conv.weight", at::randn({1003}, o)},
               {"depth_head.bias", at::randn({}, o)},
               {"camera_head.t", at::randn({16, 24}, o).t()}};  // non-contiguous
  for (const auto& [key, t] : p.teacher) {
    p.student.emplace_back(key, at::randn(t.sizes(), o) * 3.0);
  }
  return p;
}

model::NamedTensors Clone(const model::NamedTensors& tensors) {
  model::NamedTensors out;
  for (const auto& [key, t] : tensors) out.emplace_back(key, t.clone());
  return out;
}

bool BitEqual(const at::Tensor& a, const at::Tensor& b) {
  if (!a.sizes().equals(b.sizes()) || a.scalar_type() != b.scalar_type()) return false;
  const at::Tensor ca = a.contiguous(), cb = b.contiguous();
  return std::memcmp(ca.data_ptr(), cb.data_ptr(), ca.numel() * ca.element_size()) == 0;
}

// The elementwise reference of ema.hpp's rounding, in dtype T: m = T(t * T(mu)), then either one
// fused multiply-add fma(T(1 - mu), s, m) or two roundings T(T(1 - mu) * s) + m.
template <typename T>
void ExpectDocumentedRounding(double mu) {
  const at::ScalarType dtype = std::is_same_v<T, float> ? at::kFloat : at::kDouble;
  Pair p = MakePair(dtype, 7);
  const model::NamedTensors before = Clone(p.teacher);
  ASSERT_THAT(EmaUpdate(p.teacher, p.student, mu), IsOk());
  const T mu_t = static_cast<T>(mu);
  const T alpha_t = static_cast<T>(1.0 - mu);
  int64_t total = 0, match_fused = 0, match_plain = 0, forms_differ = 0;
  for (size_t i = 0; i < p.teacher.size(); ++i) {
    const at::Tensor t0 = before[i].second.contiguous().reshape({-1});
    const at::Tensor s = p.student[i].second.contiguous().reshape({-1});
    const at::Tensor got = p.teacher[i].second.contiguous().reshape({-1});
    for (int64_t e = 0; e < t0.numel(); ++e) {
      const T a = t0.data_ptr<T>()[e], b = s.data_ptr<T>()[e], g = got.data_ptr<T>()[e];
      volatile T m = a * mu_t;  // volatile: no contraction by this compiler
      volatile T product = alpha_t * b;
      volatile T plain = product + m;
      const T fused = std::fma(alpha_t, b, static_cast<T>(m));
      ++total;
      match_fused += (std::memcmp(&g, &fused, sizeof(T)) == 0);
      const T unfused = plain;
      match_plain += (std::memcmp(&g, &unfused, sizeof(T)) == 0);
      forms_differ += (fused != unfused);
    }
  }
  // Exactly the LibTorch expression of ema.hpp, tensor by tensor (the reproduction contract).
  for (size_t i = 0; i < p.teacher.size(); ++i) {
    const at::Tensor direct = before[i].second.clone().mul_(mu).add_(p.student[i].second, 1.0 - mu);
    EXPECT_TRUE(BitEqual(p.teacher[i].second, direct)) << p.teacher[i].first;
  }
  // Every element follows one and the same documented form (which one depends on the kernel).
  EXPECT_TRUE(match_fused == total || match_plain == total)
      << "fused matches " << match_fused << ", unfused " << match_plain << " of " << total;
  // The data separate the two forms (and so also rule out e.g. rounding mu to double only).
  EXPECT_GT(forms_differ, 0);
  std::printf("EmaUpdate %s: %s multiply-add (%lld of %lld elements tell the forms apart)\n",
              std::is_same_v<T, float> ? "float32" : "float64",
              match_fused == total ? "fused" : "unfused", static_cast<long long>(forms_differ),
              static_cast<long long>(total));
}

TEST(EmaUpdate, Float32FollowsTheDocumentedRoundingBitForBit) {
  ExpectDocumentedRounding<float>(0.996);
}

TEST(EmaUpdate, Float64FollowsTheDocumentedRoundingBitForBit) {
  ExpectDocumentedRounding<double>(0.996);
}

TEST(EmaUpdate, WritesInPlaceWithoutAutogradHistory) {
  Pair p = MakePair(at::kFloat, 3);
  for (auto& [key, t] : p.teacher) t.requires_grad_(true);
  for (auto& [key, s] : p.student) s.requires_grad_(true);
  std::vector<const void*> storage;
  for (const auto& [key, t] : p.teacher) storage.push_back(t.data_ptr());
  ASSERT_THAT(EmaUpdate(p.teacher, p.student, 0.5), IsOk());
  for (size_t i = 0; i < p.teacher.size(); ++i) {
    const at::Tensor& t = p.teacher[i].second;
    EXPECT_EQ(t.data_ptr(), storage[i]) << p.teacher[i].first;
    EXPECT_FALSE(t.grad_fn()) << p.teacher[i].first;
    EXPECT_TRUE(t.is_leaf());
    EXPECT_FALSE(t.grad().defined());
    EXPECT_FALSE(p.student[i].second.grad().defined());
  }
}

TEST(EmaUpdate, AnEmptySetIsNoWork) {
  EXPECT_TRUE(EmaUpdate({}, {}, 0.9).ok());  // the multi-tensor operators refuse empty lists
}

TEST(EmaUpdate, MomentumOneKeepsTheTeacherAndZeroCopiesTheStudent) {
  Pair p = MakePair(at::kDouble, 5);
  const model::NamedTensors before = Clone(p.teacher);
  ASSERT_THAT(EmaUpdate(p.teacher, p.student, 1.0), IsOk());
  for (size_t i = 0; i < p.teacher.size(); ++i) {
    EXPECT_TRUE(BitEqual(p.teacher[i].second, before[i].second)) << p.teacher[i].first;
  }
  ASSERT_THAT(EmaUpdate(p.teacher, p.student, 0.0), IsOk());
  for (size_t i = 0; i < p.teacher.size(); ++i) {
    EXPECT_TRUE(BitEqual(p.teacher[i].second, p.student[i].second)) << p.teacher[i].first;
  }
}

TEST(EmaUpdate, RefusesMismatchedKeysAndLeavesTheTeacherUnchanged) {
  Pair p = MakePair(at::kFloat, 11);
  p.student[2].first = "point_head.bias";
  const model::NamedTensors before = Clone(p.teacher);
  EXPECT_THAT(EmaUpdate(p.teacher, p.student, 0.9),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("student[2] 'point_head.bias': expected key 'depth_head.bias'")));
  // Pairs before the mismatch were not written either.
  for (size_t i = 0; i < p.teacher.size(); ++i) {
    EXPECT_TRUE(BitEqual(p.teacher[i].second, before[i].second)) << p.teacher[i].first;
  }
}

TEST(EmaUpdate, RefusesMismatchedShapesDtypesLengthsAndMomentum) {
  Pair p = MakePair(at::kFloat, 13);
  Pair shape = MakePair(at::kFloat, 13);
  shape.student[1].second = at::zeros({1002});
  EXPECT_THAT(EmaUpdate(shape.teacher, shape.student, 0.9),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("student[1] 'depth_head.conv.weight': expected shape [1003] as "
                                 "in the teacher, got [1002]")));
  Pair dtype = MakePair(at::kFloat, 13);
  dtype.student[0].second = dtype.student[0].second.to(at::kDouble);
  EXPECT_THAT(EmaUpdate(dtype.teacher, dtype.student, 0.9),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected dtype Float")));
  Pair length = MakePair(at::kFloat, 13);
  length.student.pop_back();
  EXPECT_THAT(EmaUpdate(length.teacher, length.student, 0.9),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected 4 tensors")));
  EXPECT_THAT(EmaUpdate(p.teacher, p.student, 1.5),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("momentum")));
  EXPECT_THAT(EmaUpdate(p.teacher, p.student, std::nan("")),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("momentum")));
  Pair undefined = MakePair(at::kFloat, 13);
  undefined.student[3].second = at::Tensor();
  EXPECT_THAT(EmaUpdate(undefined.teacher, undefined.student, 0.9),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("undefined")));
}

TEST(CopyInto, CopiesEveryTensorExactlyIntoTheExistingStorage) {
  Pair p = MakePair(at::kDouble, 17);
  for (auto& [key, t] : p.teacher) t.requires_grad_(true);
  std::vector<const void*> storage;
  for (const auto& [key, t] : p.teacher) storage.push_back(t.data_ptr());
  ASSERT_THAT(CopyInto(p.teacher, p.student), IsOk());
  for (size_t i = 0; i < p.teacher.size(); ++i) {
    EXPECT_TRUE(BitEqual(p.teacher[i].second, p.student[i].second)) << p.teacher[i].first;
    EXPECT_EQ(p.teacher[i].second.data_ptr(), storage[i]);
    EXPECT_FALSE(p.teacher[i].second.grad_fn());
  }
  // The copy does not alias the source.
  p.student[0].second.add_(1.0);
  EXPECT_FALSE(BitEqual(p.teacher[0].second, p.student[0].second));
}

TEST(CopyInto, RefusesMismatchedKeysAndShapes) {
  Pair p = MakePair(at::kFloat, 19);
  const model::NamedTensors before = Clone(p.teacher);
  p.student[3].first = "camera_head.u";
  EXPECT_THAT(CopyInto(p.teacher, p.student),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("src[3] 'camera_head.u': expected key 'camera_head.t'")));
  Pair shape = MakePair(at::kFloat, 19);
  shape.student[0].second = at::zeros({5, 37});
  EXPECT_THAT(CopyInto(shape.teacher, shape.student),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected shape [37,5]")));
  for (size_t i = 0; i < p.teacher.size(); ++i) {
    EXPECT_TRUE(BitEqual(p.teacher[i].second, before[i].second)) << p.teacher[i].first;
  }
}

}  // namespace
}  // namespace colon3r::training
