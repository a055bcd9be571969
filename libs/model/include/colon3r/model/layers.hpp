// Building blocks of VGGT (VGGT.md §3.1, §3.3, §3.4, §8) as torch::nn::Module subclasses whose
// parameter names are the official state-dict names (`weight`, `bias`, `gamma`, `qkv`, ...).
//
// Construction allocates parameters with at::empty on the given TensorOptions (any device, the
// meta device included: shapes only, no memory) and leaves them UNINITIALISED; ResetParameters()
// (see Initializable) fills them from a generator, or a checkpoint is loaded. Forward functions
// work in the dtype of the parameters (float32 or float64 on CPU; model.to(dtype)).
// Forward functions keep no mutable state (concurrent calls are as safe as the LibTorch ops).
#pragma once

#include <ATen/ATen.h>
#include <torch/nn/module.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace colon3r::model {

// A module owning parameters that need an initial value (PyTorch's defaults unless stated).
class Initializable {
 public:
  virtual ~Initializable() = default;
  virtual void ResetParameters(at::Generator& generator) = 0;
};

// Walks every submodule of `root` (itself included) and resets the Initializable ones, with a
// CPU generator seeded by `seed` (deterministic by seed; parameters must not be on meta).
void ResetAllParameters(torch::nn::Module& root, uint64_t seed);

// A child module without parameters of its own that groups others under a name, like Python's
// nn.Module() / nn.ModuleList (children "0", "1", ...) / nn.Sequential.
std::shared_ptr<torch::nn::Module> RegisterContainer(torch::nn::Module& parent,
                                                     const std::string& name);

enum class LinearInit {
  kPyTorchDefault,  // kaiming_uniform(a = sqrt(5)) weight, U(+-1/sqrt(fan_in)) bias
  kTruncNormal,     // trunc_normal(std 0.02) weight, zero bias (timm / DINOv2)
};

// y = x W^T + b. weight [out,in], bias [out].
//
// Optionally with a low-rank adapter (LoRA, lora.hpp): y = x W^T + b + (alpha/r) (x A^T) B^T,
// A = `lora_A` [r,in], B = `lora_B` [out,r], registered as parameters of this module (state-dict
// keys `<linear key>.lora_A` / `.lora_B`). ResetParameters() leaves the adapter untouched.
class Linear : public torch::nn::Module, public Initializable {
 public:
  Linear(int64_t in_features, int64_t out_features, bool bias, const at::TensorOptions& options,
         LinearInit init = LinearInit::kPyTorchDefault);
  at::Tensor Forward(const at::Tensor& x) const;
  void ResetParameters(at::Generator& generator) override;
  const at::Tensor& weight() const { return weight_; }
  const at::Tensor& bias() const { return bias_; }  // undefined without bias
  int64_t in_features() const { return weight_.size(1); }
  int64_t out_features() const { return weight_.size(0); }

  // Registers lora_A [r,in] and lora_B [out,r] (dtype and device of the weight; COLON3R_CHECKed,
  // as is the absence of an adapter) with scale alpha / r. The tensors are used, not copied.
  void AttachLowRankAdapter(const at::Tensor& lora_a, const at::Tensor& lora_b, double alpha);
  // Unregisters lora_A / lora_B (no-op without an adapter). The weight is not changed.
  void DetachLowRankAdapter();
  bool has_low_rank_adapter() const { return lora_a_.defined(); }
  const at::Tensor& lora_a() const { return lora_a_; }  // [r,in], undefined without adapter
  const at::Tensor& lora_b() const { return lora_b_; }  // [out,r]
  double lora_alpha() const { return lora_alpha_; }
  int64_t lora_rank() const { return lora_a_.defined() ? lora_a_.size(0) : 0; }

 private:
  at::Tensor weight_;
  at::Tensor bias_;
  LinearInit init_;
  at::Tensor lora_a_;
  at::Tensor lora_b_;
  double lora_alpha_ = 0.0;
};

// LayerNorm over the last dim. eps is part of the architecture (1e-6 DINO and adaLN, 1e-5 else).
class LayerNorm : public torch::nn::Module, public Initializable {
 public:
  LayerNorm(int64_t dim, double eps, bool affine, const at::TensorOptions& options);
  at::Tensor Forward(const at::Tensor& x) const;
  void ResetParameters(at::Generator& generator) override;
  const at::Tensor& weight() const { return weight_; }  // [dim], undefined without affine
  const at::Tensor& bias() const { return bias_; }
  double eps() const { return eps_; }

 private:
  at::Tensor weight_;
  at::Tensor bias_;
  int64_t dim_;
  double eps_;
};

// x * gamma (LayerScale). gamma [dim].
class LayerScale : public torch::nn::Module, public Initializable {
 public:
  LayerScale(int64_t dim, double init_value, const at::TensorOptions& options);
  at::Tensor Forward(const at::Tensor& x) const { return folded_ ? x : x * gamma_; }
  void ResetParameters(at::Generator& generator) override;
  const at::Tensor& gamma() const { return gamma_; }
  // For inference: gamma * linear(x) becomes linear(x) of `linear`'s output rows (weight, bias,
  // lora_B) scaled by gamma, and gamma ones, so the model stays a valid VGGT whose LayerScale is
  // skipped (one element-wise pass less per sublayer). Needs linear's out_features == dim and the
  // same dtype and device; one-way (the weights are changed in place, without autograd); weights
  // loaded into this module afterwards would have their gamma ignored.
  void FoldInto(Linear& linear);
  bool folded() const { return folded_; }

 private:
  at::Tensor gamma_;
  double init_value_;
  bool folded_ = false;
};

// 2-D convolution. weight [out,in,k,k], bias [out].
class Conv2d : public torch::nn::Module, public Initializable {
 public:
  Conv2d(int64_t in_channels, int64_t out_channels, int64_t kernel, int64_t stride, int64_t padding,
         bool bias, const at::TensorOptions& options);
  at::Tensor Forward(const at::Tensor& x) const;
  void ResetParameters(at::Generator& generator) override;
  const at::Tensor& weight() const { return weight_; }
  const at::Tensor& bias() const { return bias_; }  // undefined without bias
  int64_t stride() const { return stride_; }
  int64_t padding() const { return padding_; }

 private:
  at::Tensor weight_;
  at::Tensor bias_;
  int64_t stride_;
  int64_t padding_;
};

// 2-D transposed convolution, padding 0. weight [in,out,k,k] (PyTorch layout), bias [out].
class ConvTranspose2d : public torch::nn::Module, public Initializable {
 public:
  ConvTranspose2d(int64_t in_channels, int64_t out_channels, int64_t kernel, int64_t stride,
                  const at::TensorOptions& options);
  at::Tensor Forward(const at::Tensor& x) const;
  void ResetParameters(at::Generator& generator) override;
  const at::Tensor& weight() const { return weight_; }
  const at::Tensor& bias() const { return bias_; }
  int64_t stride() const { return stride_; }

 private:
  at::Tensor weight_;
  at::Tensor bias_;
  int64_t stride_;
};

// fc1 -> exact (erf) GELU -> fc2.
class Mlp : public torch::nn::Module {
 public:
  Mlp(int64_t in_features, int64_t hidden_features, int64_t out_features,
      const at::TensorOptions& options, LinearInit init = LinearInit::kPyTorchDefault);
  at::Tensor Forward(const at::Tensor& x) const;
  Linear& fc1() const { return *fc1_; }
  Linear& fc2() const { return *fc2_; }

 private:
  std::shared_ptr<Linear> fc1_;
  std::shared_ptr<Linear> fc2_;
};

// VGGT's 2-D rotary position embedding (§3.3): the first half of each head vector is rotated
// with the y coordinate, the second with x; inside each half "rotate half" with
// inv_freq_j = 1 / base^(2j/F) computed in float32; tables of length max(pos)+1 in the dtype
// of q/k (angles in float32, then cast, then cos/sin). The per-position cos / sin rows are
// gathered once at construction (every block of a forward shares them), so Apply is
// element-wise work only, with no host synchronisation (CUDA-graph capturable).
class Rope2D {
 public:
  // positions: [B',N,2] int64 (y, x); specials at (0,0), patches at (y+1, x+1). B' may be 1
  // and broadcast against the batch of Apply's input. table_length: max(positions) + 1 when
  // the caller knows it (no device -> host read); 0 reads it from `positions`.
  Rope2D(at::Tensor positions, int64_t head_dim, at::ScalarType dtype, double base = 100.0,
         int64_t table_length = 0);
  // t: [B,heads,N,head_dim] with B == B' or B' == 1 -> same shape.
  at::Tensor Apply(const at::Tensor& t) const;
  const at::Tensor& positions() const { return positions_; }
  // [table_length, head_dim/2] angle tables of the given dtype (row p: coordinate p).
  const at::Tensor& cos_table() const { return cos_table_; }
  const at::Tensor& sin_table() const { return sin_table_; }
  // The same embedding from tables made earlier (cos_table() / sin_table() of a Rope2D built for
  // these positions): no new angles, only the gathers.
  static Rope2D FromTables(at::Tensor positions, at::Tensor cos_table, at::Tensor sin_table);

 private:
  Rope2D() = default;
  void GatherRows();

  at::Tensor positions_;
  at::Tensor cos_table_, sin_table_;
  // [B',1,N,head_dim/2] rows of the cos / sin tables at the y and x coordinates.
  at::Tensor cos_y_, sin_y_, cos_x_, sin_x_;
};

// The fused q/k LayerNorm + RoPE kernel (src/qk_norm_rope.cu) replaces those ~25 operators of
// Attention::Forward when it applies: a CUDA build, CUDA inputs, QK-norm and RoPE both on, no
// autograd (GradMode off: inference, the teacher, the reference), no autocast, and one dtype
// (float32, float16 or bfloat16) for the qkv output, the norms and the RoPE tables. On by
// default, or as COLON3R_FUSED_QK_NORM_ROPE (on/off/1/0) says; process-wide switch for A/B
// benchmarks and the GPU tests (thread-safe).
void SetFusedQkNormRope(bool enabled);
bool FusedQkNormRopeEnabled();
// Which kernel of it: the vectorised one where it applies (16-byte loads, a head vector in
// registers; head_dim 64 among others), on unless COLON3R_QK_NORM_ROPE_VECTORISED=off (or 0),
// else the warp-per-row one. Process-wide, for the A/B and the GPU tests of both.
void SetQkNormRopeVectorised(bool enabled);
bool QkNormRopeVectorisedEnabled();

// Multi-head self-attention (§3.4): qkv Linear (outputs [q|k|v], head-major), optional QK
// LayerNorm (eps 1e-5) on each head vector, optional RoPE after it, softmax(q k^T/sqrt(d)) v
// (colon3r::ScaledDotProductAttention), heads concatenated, proj Linear.
class Attention : public torch::nn::Module {
 public:
  Attention(int64_t dim, int64_t num_heads, bool qk_norm, const at::TensorOptions& options,
            LinearInit init = LinearInit::kPyTorchDefault);
  // x: [B,N,dim]; rope may be null (no rotary embedding).
  at::Tensor Forward(const at::Tensor& x, const Rope2D* rope) const;
  int64_t num_heads() const { return num_heads_; }
  Linear& qkv() const { return *qkv_; }
  Linear& proj() const { return *proj_; }
  bool has_qk_norm() const { return q_norm_ != nullptr; }

 private:
  std::shared_ptr<Linear> qkv_;
  std::shared_ptr<LayerNorm> q_norm_;  // null without QK-norm
  std::shared_ptr<LayerNorm> k_norm_;
  std::shared_ptr<Linear> proj_;
  int64_t num_heads_;
};

struct BlockOptions {
  int64_t dim = 0;
  int64_t num_heads = 0;
  int64_t mlp_ratio = 4;
  double norm_eps = 1e-5;     // 1e-6 in DINO
  bool qk_norm = false;       // true in the aggregator
  double layer_scale = 0.01;  // LayerScale init value (1.0 in DINO)
  LinearInit linear_init = LinearInit::kPyTorchDefault;
};

// Pre-norm transformer block: x += ls1(attn(norm1(x))); x += ls2(mlp(norm2(x))).
class Block : public torch::nn::Module {
 public:
  Block(const BlockOptions& block_options, const at::TensorOptions& options);
  // x: [B,N,dim] -> [B,N,dim].
  at::Tensor Forward(const at::Tensor& x, const Rope2D* rope = nullptr) const;
  Attention& attn() const { return *attn_; }
  Mlp& mlp() const { return *mlp_; }
  // ls1 into attn.proj, ls2 into mlp.fc2 (LayerScale::FoldInto).
  void FoldLayerScale();

 private:
  std::shared_ptr<LayerNorm> norm1_;
  std::shared_ptr<Attention> attn_;
  std::shared_ptr<LayerScale> ls1_;
  std::shared_ptr<LayerNorm> norm2_;
  std::shared_ptr<Mlp> mlp_;
  std::shared_ptr<LayerScale> ls2_;
};

// block.Forward(x, rope) without keeping its activations (activation checkpointing): the forward
// runs without autograd, and the backward runs it again with autograd (under the autocast state
// the forward had) and back-propagates through that, into x and into the block's parameters. Equal
// to block.Forward, values and gradients, on the CPU bit for bit (no randomness in a block). With
// autograd off it is block.Forward. The block must outlive the backward.
at::Tensor CheckpointedForward(const Block& block, const at::Tensor& x, const Rope2D* rope);

// A list of blocks registered as children "0".."n-1" of a container named `name` of `parent`.
std::vector<std::shared_ptr<Block>> RegisterBlocks(torch::nn::Module& parent,
                                                   const std::string& name, int64_t count,
                                                   const BlockOptions& block_options,
                                                   const at::TensorOptions& options);

}  // namespace colon3r::model
