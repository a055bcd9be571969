// The one place where LibTorch 1.13 (Debian, CPU) and 2.x (CUDA, GPU machine) differ.
// Every version-specific call goes through a function here.
#pragma once

#include <ATen/ATen.h>
#include <torch/version.h>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"

#define COLON3R_TORCH_AT_LEAST(major, minor) \
  (TORCH_VERSION_MAJOR > (major) ||          \
   (TORCH_VERSION_MAJOR == (major) && TORCH_VERSION_MINOR >= (minor)))

namespace colon3r {

// "1.13.1" / "2.11.0".
std::string TorchVersionString();

// Seeds LibTorch's default CPU generator only. at::manual_seed also seeds every CUDA device,
// which initialises CUDA in processes that never use it (tests, CPU tools).
void ManualSeedCpu(uint64_t seed);

// True when this build links CUDA-enabled LibTorch and a CUDA device is visible.
bool CudaAvailable();

// Attention without mask or dropout: softmax(q k^T / sqrt(D)) v for q [...,Nq,D] and
// k, v [...,Nk,D] (same leading dims and dtype) -> [...,Nq,D]. LibTorch >= 2.0:
// at::scaled_dot_product_attention (fused kernels, autograd-aware); 1.13: the plain formula
// (q * D^-1/2) k^T -> softmax -> v. Same math; the rounding differs by kernel.
at::Tensor ScaledDotProductAttention(const at::Tensor& q, const at::Tensor& k,
                                     const at::Tensor& v);

// The kernels at::scaled_dot_product_attention may pick (LibTorch >= 2.0, process-wide):
//   kAll        every backend allowed, PyTorch's own choice (its default);
//   kFlash      FlashAttention-2 only (fp16 / bf16 on sm80+; errors on other dtypes);
//   kEfficient  memory-efficient attention only;
//   kMath       the reference math kernel only (exact softmax; any dtype, CPU and CUDA);
//   kFlashOrEfficient  flash where it applies, else memory-efficient (no silent math fallback);
//   kCudnn      cuDNN's fused attention (LibTorch >= 2.3; bf16 / fp16 on sm80+); a float32 call,
//               which cuDNN has no kernel for, takes memory-efficient attention.
//   kAuto       chosen per call, the fastest measured (PERF.md, 2026-12-23): cuDNN for bf16 /
//               fp16 on sm90+ (LibTorch >= 2.3), else FlashAttention-2 for bf16 / fp16,
//               memory-efficient for float32, LibTorch's own choice on the CPU. The flags are
//               process-wide, so each call sets them under a lock held while it dispatches.
// On 1.13 only the plain formula exists: kMath, kAll and kAuto are accepted, the others return
// Unimplemented.
enum class AttentionBackend { kAll, kFlash, kEfficient, kMath, kFlashOrEfficient, kCudnn, kAuto };
const char* AttentionBackendName(AttentionBackend backend);  // "all", "flash", ...
Result<AttentionBackend> ParseAttentionBackend(const std::string& name);
Status SetAttentionBackend(AttentionBackend backend);

// RAII: autocast for `device` (kCUDA or kCPU) enabled or disabled with `dtype`, restoring the
// previous state (enabled flag, dtype) on destruction, with autocast's nesting counter and weight
// cache handled like torch.autocast's context manager. Thread-local, as autocast itself.
class AutocastRegion {
 public:
  AutocastRegion(at::DeviceType device, bool enabled, at::ScalarType dtype = at::kBFloat16);
  ~AutocastRegion();
  AutocastRegion(const AutocastRegion&) = delete;
  AutocastRegion& operator=(const AutocastRegion&) = delete;

 private:
  at::DeviceType device_;
  bool previous_enabled_;
  at::ScalarType previous_dtype_;
};

// RAII: cuDNN convolutions in full float32 (TF32 off) with deterministic algorithms, the previous
// flags restored on destruction (process-wide, so one at a time). For comparing two float32 paths
// through the same convolutions: with TF32 (LibTorch's default for cuDNN) two algorithms that
// cuDNN may pick for the same shape differ by TF32's rounding, ~2^-11 relative.
class ExactConvolutionsScope {
 public:
  ExactConvolutionsScope();
  ~ExactConvolutionsScope();
  ExactConvolutionsScope(const ExactConvolutionsScope&) = delete;
  ExactConvolutionsScope& operator=(const ExactConvolutionsScope&) = delete;

 private:
  bool previous_tf32_;
  bool previous_deterministic_;
};

// cuDNN's benchmark mode (torch.backends.cudnn.benchmark) as COLON3R_CUDNN_BENCHMARK says (on /
// 1, off / 0; unset: off, LibTorch's default): with it on, the first convolution of each shape
// times cuDNN's algorithms and keeps the fastest (the warm-up before a CUDA graph's capture, whose
// choice the graph then replays). Process-wide; call before the first convolution. Returns the
// mode set.
bool ApplyCudnnBenchmarkSwitch();
// Whether cuDNN's benchmark mode is on now (the process-wide flag).
bool CudnnBenchmarkEnabled();

// Whether autocast is on for `device` in this thread (the query's name moved in LibTorch 2.4).
bool AutocastActive(at::DeviceType device);
// The dtype autocast casts to for `device` in this thread (meaningful while it is active).
at::ScalarType AutocastDtypeFor(at::DeviceType device);

// CUDA helpers for benchmarks; without CUDA they do nothing / return 0.
void CudaSynchronize();
void CudaResetPeakMemory();
// Peak bytes allocated by tensors (torch.cuda.max_memory_allocated) since the last reset.
int64_t CudaPeakAllocatedBytes();
// Peak bytes reserved by the caching allocator (torch.cuda.max_memory_reserved).
int64_t CudaPeakReservedBytes();
// "NVIDIA H100 80GB HBM3" or "" without CUDA.
std::string CudaDeviceName();
// The compute capability's major number of CUDA `device` (-1: the current one), e.g. 9 for an
// H100 / H200; -1 without CUDA.
int CudaComputeCapabilityMajor(int device = -1);
// The current CUDA stream of the current device as a cudaStream_t (void* here, so that callers
// need no CUDA header), for the project's own kernels; nullptr without CUDA.
void* CurrentCudaStream();

// Runs `branches` so that the device may execute them at once: on a CUDA `device` branch 0 on the
// current stream and branch i > 0 on side stream i of the device (taken from LibTorch's pool
// once, the same on every call, so that the caching allocator caches its working set once),
// forked from the current stream and joined back into it before returning (graph capture follows
// the same fork / join); on the CPU, or with one branch, one after the other. The host enqueues
// them in turn (one thread), so the gain is the device's: independent work that alone would leave
// SMs idle. Every tensor a branch reads must stay alive until this returns (the join orders the
// later reuse of its memory). A branch that throws leaves the others unrun.
// With `shared` (tensors the side branches read that the caller's stream made): their memory is
// marked as used by every side stream (record_stream), so that freeing them while a side
// stream's work is still queued (a backward releasing what its nodes saved) does not let the
// caching allocator hand it out first: what autograd needs when the branches record a graph.
void RunConcurrently(const at::Device& device, const std::vector<std::function<void()>>& branches,
                     const std::vector<at::Tensor>& shared = {});

// After a backward through work that RunConcurrently put on side streams (autograd runs each
// node on its forward's stream): the side streams' queued work joined into the current stream
// (inside a graph capture only the side streams the capture reaches), and `tensors` (the
// gradients) marked as used by the current stream, so that reading them there is ordered after
// their writers and freeing them does not hand their memory to a side stream early. No-op on the
// CPU.
void JoinConcurrentBranches(const at::Device& device, const std::vector<at::Tensor>& tensors);

// Tensors a side stream made that the current stream reads (record_stream on the current one).
void MarkUsedOnCurrentStream(const std::vector<at::Tensor>& tensors);

// Work queued on a side stream of a CUDA device while the current stream goes on: Launch runs
// `launch` (which only queues device work, or reads on its own stream) with the device's fork
// stream current, after the current stream's work so far (the fork stream waits for it); what
// the caller queues next on its stream may then run on the device beside it. Join makes the
// current stream wait for the forked work (the host does not wait); Wait makes the host wait for
// it alone (not for the current stream's later work). On the CPU `launch` simply runs and both
// are no-ops (their Status: a CUDA error). The fork stream is one dedicated non-blocking stream
// per device, apart from LibTorch's pool (so no other lane's work, nor its cuBLAS workspace, is
// on it). One thread: the forked work and the caller's are queued in turn, never at once. A
// ForkedWork destroyed unjoined joins (so that memory the current stream frees later is not
// reused under it).
class ForkedWork {
 public:
  static Result<ForkedWork> Launch(const at::Device& device, const std::function<Status()>& launch);
  ForkedWork();
  ~ForkedWork();
  ForkedWork(ForkedWork&&) noexcept;
  ForkedWork& operator=(ForkedWork&&) noexcept;
  Status Join() noexcept;
  Status Wait() noexcept;
  // Whether the work runs on a fork stream (a CUDA device), not in place.
  bool forked() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

// A CUDA graph of a fixed-shape computation (LibTorch's at::cuda::CUDAGraph). Capture runs
// `body` `warmup` times on a side stream (cuBLAS / cuDNN handles, kernel selection), then once
// more under stream capture; Replay re-launches the captured kernels on the current stream,
// reading and writing the very device memory the captured run used (inputs copied into the
// tensors the body read; outputs are the tensors it produced). The body must not synchronise
// with the host nor copy from host memory. Without CUDA: Unavailable.
// The captures called from one stream run on one capture stream (dedicated, per device and
// calling stream): a backward captured on another stream than its forward's would run its
// autograd nodes, which follow the streams of the forward, outside the capture. Graphs captured
// from different streams (a ForkedWork's and the main one) have different cuBLAS workspaces, so
// they may replay at once. With `share_pool_with` (a graph captured before), the capture
// allocates from that graph's memory pool, so that graphs replayed in turn (a forward, then its
// backward, which reads what the forward saved) keep one working set.
class CudaGraph {
 public:
  CudaGraph();
  ~CudaGraph();
  CudaGraph(const CudaGraph&) = delete;
  CudaGraph& operator=(const CudaGraph&) = delete;

  Status Capture(const std::function<Status()>& body, int warmup = 2,
                 const CudaGraph* share_pool_with = nullptr);
  Status Replay();
  bool captured() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Runs `fn` `times` times on a side stream of the current CUDA device and waits for the device:
// the warm-up before a capture (cuBLAS / cuDNN handles and workspaces, the autograd engine's
// device thread, kernel selection), none of which may be created while capturing. Without CUDA:
// Unavailable.
Status RunOnSideStream(const std::function<Status()>& fn, int times = 1);

}  // namespace colon3r
