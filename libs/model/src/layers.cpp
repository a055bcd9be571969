#include "colon3r/model/layers.hpp"

#include <c10/core/GradMode.h>
#include <torch/csrc/autograd/autograd.h>
#include <torch/csrc/autograd/custom_function.h>

#include <ATen/CPUGeneratorImpl.h>

#include <atomic>
#include <cmath>
#include <optional>
#include <string>
#include <utility>

#include "colon3r/core/check.hpp"
#include "colon3r/core/switches.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#ifdef COLON3R_WITH_CUDA
#include "cuda_element_type.hpp"
#include "qk_norm_rope.hpp"
#endif

namespace colon3r::model {

namespace {

// On, unless COLON3R_FUSED_QK_NORM_ROPE says otherwise. The variable reaches every process of a
// run (the services inherit it), so a kernel that misbehaves on some GPU can be switched off
// without a rebuild.
ProcessSwitch g_fused_qk_norm_rope{"COLON3R_FUSED_QK_NORM_ROPE", /*unset=*/true};
// Its vectorised kernel where it applies (qk_norm_rope.hpp); off: the warp-per-row kernel, for
// the A/B (tools/gpu/bench.sh kernel) and the GPU test of both.
ProcessSwitch g_qk_norm_rope_vectorised{"COLON3R_QK_NORM_ROPE_VECTORISED", /*unset=*/true};

// Whether the fused kernel can stand in for q/k norm + RoPE on this qkv output [B,N,3*dim].
bool FusedQkNormRopeApplies(const at::Tensor& projected, const LayerNorm& q_norm,
                            const LayerNorm& k_norm, const Rope2D& rope) {
#ifdef COLON3R_WITH_CUDA
  if (!g_fused_qk_norm_rope.Enabled() || !projected.is_cuda() ||
      at::GradMode::is_enabled() || AutocastActive(at::kCUDA)) {
    return false;
  }
  const at::ScalarType type = projected.scalar_type();
  if (!cuda::ElementTypeOf(type).has_value()) return false;
  for (const at::Tensor* t : {&q_norm.weight(), &q_norm.bias(), &k_norm.weight(), &k_norm.bias()}) {
    if (t->defined() && (t->scalar_type() != type || !t->is_cuda())) return false;
  }
  return rope.cos_table().scalar_type() == type && rope.cos_table().is_cuda() &&
         q_norm.eps() == k_norm.eps();
#else
  static_cast<void>(projected);
  static_cast<void>(q_norm);
  static_cast<void>(k_norm);
  static_cast<void>(rope);
  return false;
#endif
}

// q, k: [B,heads,N,head_dim] contiguous, normalised and rotated (qk_norm_rope.hpp).
std::pair<at::Tensor, at::Tensor> FusedQkNormRope(const at::Tensor& projected, int64_t heads,
                                                  const LayerNorm& q_norm, const LayerNorm& k_norm,
                                                  const Rope2D& rope) {
#ifdef COLON3R_WITH_CUDA
  const at::Tensor qkv = projected.contiguous();
  const int64_t batch = qkv.size(0);
  const int64_t tokens = qkv.size(1);
  const int64_t head_dim = qkv.size(2) / 3 / heads;
  const at::Tensor positions = rope.positions().contiguous();
  COLON3R_CHECK(positions.dim() == 3 && positions.size(1) == tokens &&
                (positions.size(0) == 1 || positions.size(0) == batch) &&
                positions.scalar_type() == at::kLong && positions.is_cuda())
      << "RoPE positions " << positions.sizes() << " for qkv " << qkv.sizes();
  COLON3R_CHECK(head_dim % 4 == 0 && head_dim <= cuda::kQkNormRopeMaxHeadDim &&
                rope.cos_table().size(1) == head_dim / 2)
      << "fused q/k norm + RoPE: head_dim " << head_dim << ", RoPE table "
      << rope.cos_table().sizes();
  const at::Tensor cos = rope.cos_table().contiguous();
  const at::Tensor sin = rope.sin_table().contiguous();
  at::Tensor q = at::empty({batch, heads, tokens, head_dim}, qkv.options());
  at::Tensor k = at::empty_like(q);
  cuda::QkNormRopeArgs args;
  args.type = *cuda::ElementTypeOf(qkv.scalar_type());  // FusedQkNormRopeApplies checked it
  args.qkv = qkv.data_ptr();
  args.batch = batch;
  args.tokens = tokens;
  args.heads = heads;
  args.head_dim = head_dim;
  args.stride_batch = tokens * 3 * heads * head_dim;
  args.stride_token = 3 * heads * head_dim;
  args.stride_slot = heads * head_dim;
  args.stride_head = head_dim;
  auto pointer = [](const at::Tensor& t) -> const void* {
    return t.defined() ? t.data_ptr() : nullptr;
  };
  args.q_weight = pointer(q_norm.weight());
  args.q_bias = pointer(q_norm.bias());
  args.k_weight = pointer(k_norm.weight());
  args.k_bias = pointer(k_norm.bias());
  args.eps = static_cast<float>(q_norm.eps());
  args.positions = positions.data_ptr<int64_t>();
  args.positions_batch_stride = positions.size(0) == 1 ? 0 : tokens * 2;
  args.cos = cos.data_ptr();
  args.sin = sin.data_ptr();
  args.q_out = q.data_ptr();
  args.k_out = k.data_ptr();
  args.vectorised = g_qk_norm_rope_vectorised.Enabled();
  const int code = cuda::LaunchQkNormRope(args, CurrentCudaStream());
  COLON3R_CHECK(code == 0) << "fused q/k norm + RoPE launch: " << cuda::CudaErrorName(code);
  return {q, k};
#else
  static_cast<void>(projected);
  static_cast<void>(heads);
  static_cast<void>(q_norm);
  static_cast<void>(k_norm);
  static_cast<void>(rope);
  COLON3R_CHECK(false) << "fused q/k norm + RoPE needs a CUDA build";
  return {};
#endif
}

// PyTorch's kaiming_uniform_(a = sqrt(5)) bound for a weight with `fan_in`: 1/sqrt(fan_in);
// the bias uses the same bound.
void UniformFanIn(at::Tensor& t, int64_t fan_in, at::Generator& generator) {
  const double bound = fan_in > 0 ? 1.0 / std::sqrt(static_cast<double>(fan_in)) : 0.0;
  t.uniform_(-bound, bound, generator);
}

}  // namespace

void ResetAllParameters(torch::nn::Module& root, uint64_t seed) {
  at::Generator generator = at::make_generator<at::CPUGeneratorImpl>(seed);
  c10::NoGradGuard no_grad;
  // The root by reference, not through modules(include_self): that calls shared_from_this(),
  // which throws for a module that is not held by a shared_ptr (one on the stack).
  if (auto* initializable = dynamic_cast<Initializable*>(&root)) {
    initializable->ResetParameters(generator);
  }
  for (const auto& module : root.modules(/*include_self=*/false)) {
    if (auto* initializable = dynamic_cast<Initializable*>(module.get())) {
      initializable->ResetParameters(generator);
    }
  }
}

std::shared_ptr<torch::nn::Module> RegisterContainer(torch::nn::Module& parent,
                                                     const std::string& name) {
  return parent.register_module(name, std::make_shared<torch::nn::Module>("Container"));
}

Linear::Linear(int64_t in_features, int64_t out_features, bool bias,
               const at::TensorOptions& options, LinearInit init)
    : torch::nn::Module("Linear"), init_(init) {
  weight_ = register_parameter("weight", at::empty({out_features, in_features}, options));
  if (bias) bias_ = register_parameter("bias", at::empty({out_features}, options));
}

at::Tensor Linear::Forward(const at::Tensor& x) const {
  at::Tensor y = at::linear(x, weight_, bias_);
  if (!lora_a_.defined()) return y;
  // With B = 0 the adapter adds exact zeros, so a fresh adapter leaves outputs bit-identical.
  const double scale = lora_alpha_ / static_cast<double>(lora_a_.size(0));
  return y + at::linear(at::linear(x, lora_a_), lora_b_) * scale;
}

void Linear::AttachLowRankAdapter(const at::Tensor& lora_a, const at::Tensor& lora_b,
                                  double alpha) {
  COLON3R_CHECK(!has_low_rank_adapter()) << "Linear already has a low-rank adapter";
  COLON3R_CHECK(lora_a.dim() == 2 && lora_b.dim() == 2 && lora_a.size(1) == in_features() &&
                lora_b.size(0) == out_features() && lora_b.size(1) == lora_a.size(0) &&
                lora_a.size(0) >= 1)
      << "LoRA shapes A " << lora_a.sizes() << " B " << lora_b.sizes() << " for a Linear "
      << in_features() << " -> " << out_features();
  COLON3R_CHECK(lora_a.scalar_type() == weight_.scalar_type() &&
                lora_b.scalar_type() == weight_.scalar_type() &&
                lora_a.device() == weight_.device() && lora_b.device() == weight_.device())
      << "LoRA tensors must have the weight's dtype and device";
  lora_a_ = register_parameter("lora_A", lora_a);
  lora_b_ = register_parameter("lora_B", lora_b);
  lora_alpha_ = alpha;
}

void Linear::DetachLowRankAdapter() {
  if (!has_low_rank_adapter()) return;
  // torch::nn::Module has no unregister_parameter; parameters_ is its protected registry.
  parameters_.erase("lora_A");
  parameters_.erase("lora_B");
  lora_a_ = at::Tensor();
  lora_b_ = at::Tensor();
  lora_alpha_ = 0.0;
}

void Linear::ResetParameters(at::Generator& generator) {
  if (init_ == LinearInit::kTruncNormal) {
    weight_.normal_(0.0, 0.02, generator).clamp_(-2.0, 2.0);
    if (bias_.defined()) bias_.zero_();
  } else {
    UniformFanIn(weight_, weight_.size(1), generator);
    if (bias_.defined()) UniformFanIn(bias_, weight_.size(1), generator);
  }
}

LayerNorm::LayerNorm(int64_t dim, double eps, bool affine, const at::TensorOptions& options)
    : torch::nn::Module("LayerNorm"), dim_(dim), eps_(eps) {
  if (affine) {
    weight_ = register_parameter("weight", at::empty({dim}, options));
    bias_ = register_parameter("bias", at::empty({dim}, options));
  }
}

at::Tensor LayerNorm::Forward(const at::Tensor& x) const {
  return at::layer_norm(x, {dim_}, weight_, bias_, eps_);
}

void LayerNorm::ResetParameters(at::Generator& /*generator*/) {
  if (weight_.defined()) weight_.fill_(1.0);
  if (bias_.defined()) bias_.zero_();
}

LayerScale::LayerScale(int64_t dim, double init_value, const at::TensorOptions& options)
    : torch::nn::Module("LayerScale"), init_value_(init_value) {
  gamma_ = register_parameter("gamma", at::empty({dim}, options));
}

void LayerScale::ResetParameters(at::Generator& /*generator*/) {
  gamma_.fill_(init_value_);
  folded_ = false;
}

void LayerScale::FoldInto(Linear& linear) {
  if (folded_) return;
  COLON3R_CHECK(linear.out_features() == gamma_.size(0) &&
                linear.weight().scalar_type() == gamma_.scalar_type() &&
                linear.weight().device() == gamma_.device())
      << "LayerScale [" << gamma_.size(0) << "] " << gamma_.scalar_type()
      << " cannot fold into a Linear of " << linear.out_features() << " outputs, "
      << linear.weight().scalar_type();
  c10::NoGradGuard no_grad;
  const at::Tensor rows = gamma_.unsqueeze(1);
  linear.weight().mul_(rows);
  if (linear.bias().defined()) linear.bias().mul_(gamma_);
  if (linear.has_low_rank_adapter()) linear.lora_b().mul_(rows);
  gamma_.fill_(1.0);
  folded_ = true;
}

Conv2d::Conv2d(int64_t in_channels, int64_t out_channels, int64_t kernel, int64_t stride,
               int64_t padding, bool bias, const at::TensorOptions& options)
    : torch::nn::Module("Conv2d"), stride_(stride), padding_(padding) {
  weight_ =
      register_parameter("weight", at::empty({out_channels, in_channels, kernel, kernel}, options));
  if (bias) bias_ = register_parameter("bias", at::empty({out_channels}, options));
}

at::Tensor Conv2d::Forward(const at::Tensor& x) const {
  return at::conv2d(x, weight_, bias_, {stride_, stride_}, {padding_, padding_});
}

void Conv2d::ResetParameters(at::Generator& generator) {
  const int64_t fan_in = weight_.size(1) * weight_.size(2) * weight_.size(3);
  UniformFanIn(weight_, fan_in, generator);
  if (bias_.defined()) UniformFanIn(bias_, fan_in, generator);
}

ConvTranspose2d::ConvTranspose2d(int64_t in_channels, int64_t out_channels, int64_t kernel,
                                 int64_t stride, const at::TensorOptions& options)
    : torch::nn::Module("ConvTranspose2d"), stride_(stride) {
  weight_ =
      register_parameter("weight", at::empty({in_channels, out_channels, kernel, kernel}, options));
  bias_ = register_parameter("bias", at::empty({out_channels}, options));
}

at::Tensor ConvTranspose2d::Forward(const at::Tensor& x) const {
  return at::conv_transpose2d(x, weight_, bias_, {stride_, stride_}, {0, 0});
}

void ConvTranspose2d::ResetParameters(at::Generator& generator) {
  // PyTorch computes fan_in of a transposed convolution from weight dim 1 (its out channels).
  const int64_t fan_in = weight_.size(1) * weight_.size(2) * weight_.size(3);
  UniformFanIn(weight_, fan_in, generator);
  UniformFanIn(bias_, fan_in, generator);
}

Mlp::Mlp(int64_t in_features, int64_t hidden_features, int64_t out_features,
         const at::TensorOptions& options, LinearInit init)
    : torch::nn::Module("Mlp") {
  fc1_ = register_module(
      "fc1", std::make_shared<Linear>(in_features, hidden_features, true, options, init));
  fc2_ = register_module(
      "fc2", std::make_shared<Linear>(hidden_features, out_features, true, options, init));
}

at::Tensor Mlp::Forward(const at::Tensor& x) const {
  return fc2_->Forward(at::gelu(fc1_->Forward(x)));
}

Rope2D::Rope2D(at::Tensor positions, int64_t head_dim, at::ScalarType dtype, double base,
               int64_t table_length)
    : positions_(std::move(positions)) {
  COLON3R_CHECK(positions_.dim() == 3 && positions_.size(-1) == 2)
      << "RoPE positions must be [B,N,2], got " << positions_.sizes();
  COLON3R_CHECK(head_dim % 4 == 0) << "RoPE head dim " << head_dim << " is not a multiple of 4";
  // Mirrors vggt/layers/rope.py operation by operation (float32 angles, then cast).
  const int64_t dim = head_dim / 2;
  const int64_t length =
      table_length > 0 ? table_length : positions_.max().item<int64_t>() + 1;
  const auto f32 = at::TensorOptions().dtype(at::kFloat).device(positions_.device());
  const at::Tensor exponents =
      at::arange(0, dim, 2, f32.dtype(at::kLong)).to(at::kFloat) / static_cast<double>(dim);
  const at::Tensor inv_freq = at::reciprocal(at::pow(base, exponents));
  const at::Tensor steps = at::arange(length, f32);
  at::Tensor angles = at::mul(steps.unsqueeze(1), inv_freq.unsqueeze(0)).to(dtype);
  angles = at::cat({angles, angles}, -1);
  cos_table_ = angles.cos();
  sin_table_ = angles.sin();
  GatherRows();
}

Rope2D Rope2D::FromTables(at::Tensor positions, at::Tensor cos_table, at::Tensor sin_table) {
  Rope2D rope;
  rope.positions_ = std::move(positions);
  rope.cos_table_ = std::move(cos_table);
  rope.sin_table_ = std::move(sin_table);
  rope.GatherRows();
  return rope;
}

void Rope2D::GatherRows() {
  const at::Tensor y = positions_.select(-1, 0);
  const at::Tensor x = positions_.select(-1, 1);
  cos_y_ = at::embedding(cos_table_, y).unsqueeze(1);
  sin_y_ = at::embedding(sin_table_, y).unsqueeze(1);
  cos_x_ = at::embedding(cos_table_, x).unsqueeze(1);
  sin_x_ = at::embedding(sin_table_, x).unsqueeze(1);
}

at::Tensor Rope2D::Apply(const at::Tensor& t) const {
  const auto halves = t.chunk(2, -1);
  auto rotate_1d = [](const at::Tensor& x, const at::Tensor& cos, const at::Tensor& sin) {
    const int64_t half = x.size(-1) / 2;
    const at::Tensor rotated = at::cat({-x.slice(-1, half, x.size(-1)), x.slice(-1, 0, half)}, -1);
    return x * cos + rotated * sin;
  };
  return at::cat({rotate_1d(halves[0], cos_y_, sin_y_), rotate_1d(halves[1], cos_x_, sin_x_)},
                 -1);
}

void SetFusedQkNormRope(bool enabled) { g_fused_qk_norm_rope.Set(enabled); }

bool FusedQkNormRopeEnabled() { return g_fused_qk_norm_rope.Enabled(); }

void SetQkNormRopeVectorised(bool enabled) { g_qk_norm_rope_vectorised.Set(enabled); }

bool QkNormRopeVectorisedEnabled() { return g_qk_norm_rope_vectorised.Enabled(); }

Attention::Attention(int64_t dim, int64_t num_heads, bool qk_norm, const at::TensorOptions& options,
                     LinearInit init)
    : torch::nn::Module("Attention"), num_heads_(num_heads) {
  COLON3R_CHECK(dim % num_heads == 0) << "attention dim " << dim << " heads " << num_heads;
  const int64_t head_dim = dim / num_heads;
  qkv_ = register_module("qkv", std::make_shared<Linear>(dim, 3 * dim, true, options, init));
  if (qk_norm) {
    q_norm_ = register_module("q_norm", std::make_shared<LayerNorm>(head_dim, 1e-5, true, options));
    k_norm_ = register_module("k_norm", std::make_shared<LayerNorm>(head_dim, 1e-5, true, options));
  }
  proj_ = register_module("proj", std::make_shared<Linear>(dim, dim, true, options, init));
}

at::Tensor Attention::Forward(const at::Tensor& x, const Rope2D* rope) const {
  const int64_t batch = x.size(0);
  const int64_t tokens = x.size(1);
  const int64_t dim = x.size(2);
  const at::Tensor projected = qkv_->Forward(x);
  const at::Tensor qkv = projected.reshape({batch, tokens, 3, num_heads_, dim / num_heads_})
                             .permute({2, 0, 3, 1, 4});
  const at::Tensor v = qkv[2];
  if (q_norm_ && rope != nullptr && FusedQkNormRopeApplies(projected, *q_norm_, *k_norm_, *rope)) {
    const auto [q, k] = FusedQkNormRope(projected, num_heads_, *q_norm_, *k_norm_, *rope);
    const at::Tensor out = ScaledDotProductAttention(q, k, v);
    return proj_->Forward(out.transpose(1, 2).reshape({batch, tokens, dim}));
  }
  at::Tensor q = qkv[0];
  at::Tensor k = qkv[1];
  if (q_norm_) {
    q = q_norm_->Forward(q);
    k = k_norm_->Forward(k);
  }
  if (rope != nullptr) {
    q = rope->Apply(q);
    k = rope->Apply(k);
  }
  const at::Tensor out = ScaledDotProductAttention(q, k, v);
  return proj_->Forward(out.transpose(1, 2).reshape({batch, tokens, dim}));
}

Block::Block(const BlockOptions& o, const at::TensorOptions& options) : torch::nn::Module("Block") {
  norm1_ = register_module("norm1", std::make_shared<LayerNorm>(o.dim, o.norm_eps, true, options));
  attn_ = register_module(
      "attn", std::make_shared<Attention>(o.dim, o.num_heads, o.qk_norm, options, o.linear_init));
  ls1_ = register_module("ls1", std::make_shared<LayerScale>(o.dim, o.layer_scale, options));
  norm2_ = register_module("norm2", std::make_shared<LayerNorm>(o.dim, o.norm_eps, true, options));
  mlp_ = register_module(
      "mlp", std::make_shared<Mlp>(o.dim, o.dim * o.mlp_ratio, o.dim, options, o.linear_init));
  ls2_ = register_module("ls2", std::make_shared<LayerScale>(o.dim, o.layer_scale, options));
}

void Block::FoldLayerScale() {
  ls1_->FoldInto(attn_->proj());
  ls2_->FoldInto(mlp_->fc2());
}

at::Tensor Block::Forward(const at::Tensor& x, const Rope2D* rope) const {
  at::Tensor y = x + ls1_->Forward(attn_->Forward(norm1_->Forward(x), rope));
  return y + ls2_->Forward(mlp_->Forward(norm2_->Forward(y)));
}

namespace {

// The autograd node of CheckpointedForward. Inputs: x, the block's parameters (so that the output
// needs a gradient whenever one of them does, even when x does not), the block and the RoPE (by
// address; the RoPE's tensors are kept in the context, the Rope2D itself is the caller's local).
// The parameters get their gradients from the inner backward (reentrant), so the node returns
// none for them.
struct BlockCheckpoint : public torch::autograd::Function<BlockCheckpoint> {
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& x,
                            at::TensorList parameters, int64_t block_address,
                            int64_t rope_address) {
    const auto* rope = reinterpret_cast<const Rope2D*>(rope_address);
    const at::DeviceType device = x.device().type();
    ctx->saved_data["block"] = block_address;
    ctx->saved_data["x_requires_grad"] = x.requires_grad();
    ctx->saved_data["parameters"] = static_cast<int64_t>(parameters.size());
    ctx->saved_data["autocast"] = AutocastActive(device);
    ctx->saved_data["autocast_dtype"] = static_cast<int64_t>(AutocastDtypeFor(device));
    ctx->saved_data["rope"] = rope != nullptr;
    if (rope != nullptr) {
      ctx->saved_data["positions"] = rope->positions();
      ctx->saved_data["cos"] = rope->cos_table();
      ctx->saved_data["sin"] = rope->sin_table();
    }
    ctx->save_for_backward({x});
    return reinterpret_cast<const Block*>(block_address)->Forward(x, rope);
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const at::Tensor saved = ctx->get_saved_variables()[0];
    const auto* block = reinterpret_cast<const Block*>(ctx->saved_data["block"].toInt());
    const bool x_grad = ctx->saved_data["x_requires_grad"].toBool();
    std::optional<Rope2D> rope;
    if (ctx->saved_data["rope"].toBool()) {
      rope.emplace(Rope2D::FromTables(ctx->saved_data["positions"].toTensor(),
                                      ctx->saved_data["cos"].toTensor(),
                                      ctx->saved_data["sin"].toTensor()));
    }
    const at::Tensor input = saved.detach().requires_grad_(x_grad);
    at::Tensor y;
    {
      torch::autograd::AutoGradMode grad(true);
      std::optional<AutocastRegion> region;
      if (ctx->saved_data["autocast"].toBool()) {
        region.emplace(input.device().type(), true,
                       static_cast<at::ScalarType>(ctx->saved_data["autocast_dtype"].toInt()));
      }
      y = block->Forward(input, rope ? &*rope : nullptr);
    }
    torch::autograd::backward({y}, {grads[0].defined() ? grads[0] : at::zeros_like(y)});
    torch::autograd::variable_list out;
    out.push_back(x_grad ? input.grad() : at::Tensor());
    const int64_t parameters = ctx->saved_data["parameters"].toInt();
    for (int64_t i = 0; i < parameters + 2; ++i) out.emplace_back();
    return out;
  }
};

}  // namespace

at::Tensor CheckpointedForward(const Block& block, const at::Tensor& x, const Rope2D* rope) {
  if (!at::GradMode::is_enabled()) return block.Forward(x, rope);
  const std::vector<at::Tensor> parameters = block.parameters();
  return BlockCheckpoint::apply(x, at::TensorList(parameters),
                                reinterpret_cast<int64_t>(&block),
                                reinterpret_cast<int64_t>(rope));
}

std::vector<std::shared_ptr<Block>> RegisterBlocks(torch::nn::Module& parent,
                                                   const std::string& name, int64_t count,
                                                   const BlockOptions& block_options,
                                                   const at::TensorOptions& options) {
  auto container = RegisterContainer(parent, name);
  std::vector<std::shared_ptr<Block>> blocks;
  for (int64_t i = 0; i < count; ++i) {
    blocks.push_back(container->register_module(std::to_string(i),
                                                std::make_shared<Block>(block_options, options)));
  }
  return blocks;
}

}  // namespace colon3r::model
