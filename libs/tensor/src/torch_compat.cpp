#include "colon3r/tensor/torch_compat.hpp"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Context.h>
#include <ATen/autocast_mode.h>
#include <c10/core/GradMode.h>

#ifdef COLON3R_WITH_CUDA
#include <ATen/cuda/CUDAEvent.h>
#include <ATen/cuda/CUDAGraph.h>
#include <c10/cuda/CUDACachingAllocator.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAFunctions.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>
#include <cuda_runtime_api.h>
#endif

#include <algorithm>
#include <atomic>
#include <map>
#include <string>
#include <tuple>
#include <mutex>
#include <utility>

#include <cmath>

#include "colon3r/core/switches.hpp"

namespace colon3r {

std::string TorchVersionString() {
  return std::to_string(TORCH_VERSION_MAJOR) + "." + std::to_string(TORCH_VERSION_MINOR) + "." +
         std::to_string(TORCH_VERSION_PATCH);
}

void ManualSeedCpu(uint64_t seed) {
  at::Generator generator = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(generator.mutex());
  generator.set_current_seed(seed);
}

bool CudaAvailable() { return at::hasCUDA(); }

namespace {
ProcessSwitch g_cudnn_benchmark{"COLON3R_CUDNN_BENCHMARK", /*unset=*/false};
}  // namespace

bool ApplyCudnnBenchmarkSwitch() {
  const bool on = g_cudnn_benchmark.Enabled();
  at::globalContext().setBenchmarkCuDNN(on);
  return on;
}

bool CudnnBenchmarkEnabled() { return at::globalContext().benchmarkCuDNN(); }

ExactConvolutionsScope::ExactConvolutionsScope()
    : previous_tf32_(at::globalContext().allowTF32CuDNN()),
      previous_deterministic_(at::globalContext().deterministicCuDNN()) {
  at::globalContext().setAllowTF32CuDNN(false);
  at::globalContext().setDeterministicCuDNN(true);
}

ExactConvolutionsScope::~ExactConvolutionsScope() {
  at::globalContext().setAllowTF32CuDNN(previous_tf32_);
  at::globalContext().setDeterministicCuDNN(previous_deterministic_);
}

#if COLON3R_TORCH_AT_LEAST(2, 0)
namespace {
// The backend SetAttentionBackend chose last (process-wide, as LibTorch's own SDP flags).
std::atomic<AttentionBackend> g_attention_backend{AttentionBackend::kAll};
std::mutex g_attention_mutex;

// Which kernels at::scaled_dot_product_attention may take: LibTorch's process-wide flags.
struct SdpFlags {
  bool flash = false, efficient = false, math = false, cudnn = false;
  bool operator==(const SdpFlags& o) const {
    return flash == o.flash && efficient == o.efficient && math == o.math && cudnn == o.cudnn;
  }
};

SdpFlags FlagsOf(AttentionBackend backend) {
  const bool all = backend == AttentionBackend::kAll;
  SdpFlags f;
  f.flash = all || backend == AttentionBackend::kFlash ||
            backend == AttentionBackend::kFlashOrEfficient;
  f.efficient = all || backend == AttentionBackend::kEfficient ||
                backend == AttentionBackend::kFlashOrEfficient;
  f.math = all || backend == AttentionBackend::kMath;
  f.cudnn = all || backend == AttentionBackend::kCudnn;
  return f;
}

// Sets the flags; the caller holds g_attention_mutex. `all` also allows the "overrideable"
// backend (other devices' kernels, 2.5+), which answers "Invalid backend" for CUDA inputs when
// it is reached: off unless every backend is allowed, so that a refused choice says why
// (LibTorch's "... not used because" warnings) instead.
void ApplyFlags(const SdpFlags& f, bool all) {
  at::globalContext().setSDPUseFlash(f.flash);
  at::globalContext().setSDPUseMemEfficient(f.efficient);
  at::globalContext().setSDPUseMath(f.math);
#if COLON3R_TORCH_AT_LEAST(2, 3)
  at::globalContext().setSDPUseCuDNN(f.cudnn);
#endif
#if COLON3R_TORCH_AT_LEAST(2, 5)
  at::globalContext().setSDPUseOverrideable(all);
#endif
  (void)all;
}

// kAuto's choice for one call, from the 2026-12-23 H100 / H200 measurements (PERF.md): cuDNN's
// fused attention for bf16 / fp16 on sm90+ (8 frames 145.7 -> 129.8 ms, 32 frames 997.5 -> 844.2
// ms on an H100 against FlashAttention-2; per call 1.18 vs 1.76 ms for the 8-frame global
// attention), FlashAttention-2 for half types elsewhere (cuDNN unmeasured there), memory-efficient
// attention for float32 (flash and cuDNN have no float32 kernel; the math kernel materialises the
// N x N scores), and LibTorch's own choice on the CPU.
SdpFlags AutoFlags(const at::Tensor& q) {
  SdpFlags f;
  if (!q.is_cuda()) return FlagsOf(AttentionBackend::kAll);
  const bool half = q.scalar_type() == at::kBFloat16 || q.scalar_type() == at::kHalf;
  if (!half) {
    f.efficient = true;
    return f;
  }
#if COLON3R_TORCH_AT_LEAST(2, 3)
  if (CudaComputeCapabilityMajor(q.device().index()) >= 9) {
    f.cudnn = true;
    return f;
  }
#endif
  f.flash = true;
  return f;
}
// What kAuto's last call set (under g_attention_mutex; SetAttentionBackend clears it).
SdpFlags g_auto_flags;
bool g_auto_applied = false;
}  // namespace
#endif

at::Tensor ScaledDotProductAttention(const at::Tensor& q, const at::Tensor& k,
                                     const at::Tensor& v) {
#if COLON3R_TORCH_AT_LEAST(2, 0)
  const AttentionBackend backend = g_attention_backend.load();
  if (backend == AttentionBackend::kAuto) {
    // The flags are process-wide: set for this call and held until it has been dispatched.
    std::lock_guard<std::mutex> lock(g_attention_mutex);
    const SdpFlags want = AutoFlags(q);
    if (!g_auto_applied || !(want == g_auto_flags)) {
      ApplyFlags(want, /*all=*/false);
      g_auto_flags = want;
      g_auto_applied = true;
    }
    return at::scaled_dot_product_attention(q, k, v);
  }
#endif
#if COLON3R_TORCH_AT_LEAST(2, 3)
  // cuDNN has no float32 kernel, and VGGT runs float32 attention where the official model does
  // (the camera head's trunk outside autocast): under kCudnn such a call takes memory-efficient
  // attention, switched on for this call only.
  if (q.scalar_type() == at::kFloat && backend == AttentionBackend::kCudnn) {
    std::lock_guard<std::mutex> lock(g_attention_mutex);
    // Off again on every exit, a throwing call included: kCudnn must stay cuDNN-only for bf16.
    struct EfficientForThisCall {
      EfficientForThisCall() { at::globalContext().setSDPUseMemEfficient(true); }
      ~EfficientForThisCall() { at::globalContext().setSDPUseMemEfficient(false); }
      EfficientForThisCall(const EfficientForThisCall&) = delete;
      EfficientForThisCall& operator=(const EfficientForThisCall&) = delete;
    } efficient;
    return at::scaled_dot_product_attention(q, k, v);
  }
#endif
#if COLON3R_TORCH_AT_LEAST(2, 0)
  return at::scaled_dot_product_attention(q, k, v);
#else
  const double scale = std::pow(static_cast<double>(q.size(-1)), -0.5);  // Python d**-0.5
  return at::matmul(at::softmax(at::matmul(q * scale, k.transpose(-2, -1)), -1), v);
#endif
}

const char* AttentionBackendName(AttentionBackend backend) {
  switch (backend) {
    case AttentionBackend::kAll: return "all";
    case AttentionBackend::kFlash: return "flash";
    case AttentionBackend::kEfficient: return "efficient";
    case AttentionBackend::kMath: return "math";
    case AttentionBackend::kFlashOrEfficient: return "flash_or_efficient";
    case AttentionBackend::kCudnn: return "cudnn";
    case AttentionBackend::kAuto: return "auto";
  }
  return "?";
}

Result<AttentionBackend> ParseAttentionBackend(const std::string& name) {
  for (AttentionBackend b :
       {AttentionBackend::kAll, AttentionBackend::kFlash, AttentionBackend::kEfficient,
        AttentionBackend::kMath, AttentionBackend::kFlashOrEfficient, AttentionBackend::kCudnn,
        AttentionBackend::kAuto}) {
    if (name == AttentionBackendName(b)) return b;
  }
  return InvalidArgumentError("attention backend '" + name +
                              "': expected all, flash, efficient, math, flash_or_efficient, "
                              "cudnn or auto");
}

Status SetAttentionBackend(AttentionBackend backend) {
#if COLON3R_TORCH_AT_LEAST(2, 0)
#if !COLON3R_TORCH_AT_LEAST(2, 3)
  if (backend == AttentionBackend::kCudnn) {
    return UnimplementedError("attention backend 'cudnn' needs LibTorch >= 2.3 (this is " +
                              TorchVersionString() + ")");
  }
#endif
  std::lock_guard<std::mutex> lock(g_attention_mutex);
  // kAuto sets the flags per call; until its first call, LibTorch's own choice.
  const AttentionBackend flags = backend == AttentionBackend::kAuto ? AttentionBackend::kAll : backend;
  ApplyFlags(FlagsOf(flags), flags == AttentionBackend::kAll);
  g_auto_applied = false;
  g_attention_backend.store(backend);
  return OkStatus();
#else
  if (backend == AttentionBackend::kAll || backend == AttentionBackend::kMath ||
      backend == AttentionBackend::kAuto) {
    return OkStatus();
  }
  return UnimplementedError(std::string("attention backend '") + AttentionBackendName(backend) +
                            "' needs LibTorch >= 2.0 (this is " + TorchVersionString() + ")");
#endif
}

namespace {
bool AutocastEnabled(at::DeviceType device) {
#if COLON3R_TORCH_AT_LEAST(2, 4)
  return at::autocast::is_autocast_enabled(device);
#else
  return device == at::kCUDA ? at::autocast::is_enabled() : at::autocast::is_cpu_enabled();
#endif
}
at::ScalarType AutocastDtype(at::DeviceType device) {
#if COLON3R_TORCH_AT_LEAST(2, 4)
  return at::autocast::get_autocast_dtype(device);
#else
  return device == at::kCUDA ? at::autocast::get_autocast_gpu_dtype()
                             : at::autocast::get_autocast_cpu_dtype();
#endif
}
void SetAutocast(at::DeviceType device, bool enabled, at::ScalarType dtype) {
#if COLON3R_TORCH_AT_LEAST(2, 4)
  at::autocast::set_autocast_enabled(device, enabled);
  at::autocast::set_autocast_dtype(device, dtype);
#else
  if (device == at::kCUDA) {
    at::autocast::set_enabled(enabled);
    at::autocast::set_autocast_gpu_dtype(dtype);
  } else {
    at::autocast::set_cpu_enabled(enabled);
    at::autocast::set_autocast_cpu_dtype(dtype);
  }
#endif
}
}  // namespace

AutocastRegion::AutocastRegion(at::DeviceType device, bool enabled, at::ScalarType dtype)
    : device_(device),
      previous_enabled_(AutocastEnabled(device)),
      previous_dtype_(AutocastDtype(device)) {
  SetAutocast(device, enabled, dtype);
  at::autocast::increment_nesting();
}

AutocastRegion::~AutocastRegion() {
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
  SetAutocast(device_, previous_enabled_, previous_dtype_);
}

bool AutocastActive(at::DeviceType device) { return AutocastEnabled(device); }

at::ScalarType AutocastDtypeFor(at::DeviceType device) { return AutocastDtype(device); }

void* CurrentCudaStream() {
#ifdef COLON3R_WITH_CUDA
  if (at::hasCUDA()) return c10::cuda::getCurrentCUDAStream().stream();
#endif
  return nullptr;
}

int CudaComputeCapabilityMajor(int device) {
#ifdef COLON3R_WITH_CUDA
  if (!at::hasCUDA()) return -1;
  if (device < 0) device = c10::cuda::current_device();
  static std::mutex mutex;
  static std::map<int, int> majors;  // per device, asked once
  std::lock_guard<std::mutex> lock(mutex);
  auto it = majors.find(device);
  if (it == majors.end()) {
    int major = -1;
    if (cudaDeviceGetAttribute(&major, cudaDevAttrComputeCapabilityMajor, device) != cudaSuccess) {
      major = -1;
    }
    it = majors.emplace(device, major).first;
  }
  return it->second;
#else
  (void)device;
  return -1;
#endif
}

#ifdef COLON3R_WITH_CUDA
namespace {
// RunConcurrently's side stream `i` of `device`: the same one on every call. The caching
// allocator keeps freed blocks per stream; a fresh pool stream per call (LibTorch hands out 32 in
// turn) left a cached copy of a branch's working set on each, 73 GiB reserved and then out of
// memory after a benchmark's few hundred 8-frame forwards on an H100 (2026-12-23).
c10::cuda::CUDAStream SideStream(c10::DeviceIndex device, size_t i) {
  static std::mutex mutex;
  static std::map<std::pair<int, size_t>, c10::cuda::CUDAStream> streams;
  std::lock_guard<std::mutex> lock(mutex);
  const std::pair<int, size_t> key(device, i);
  auto it = streams.find(key);
  if (it == streams.end()) {
    it = streams.emplace(key, c10::cuda::getStreamFromPool(false, device)).first;
  }
  return it->second;
}
}  // namespace
#endif

#ifdef COLON3R_WITH_CUDA
namespace {
// A non-blocking stream of `device` of its own (not from LibTorch's pool of 32, which hands its
// streams out in turn and so may give two lanes the same one), made once per (purpose, key) and
// kept for the process.
c10::cuda::CUDAStream DedicatedStream(c10::DeviceIndex device, const std::string& purpose,
                                      int64_t key) {
  static std::mutex mutex;
  static std::map<std::tuple<int, std::string, int64_t>, c10::cuda::CUDAStream> streams;
  std::lock_guard<std::mutex> lock(mutex);
  const auto id = std::make_tuple(static_cast<int>(device), purpose, key);
  auto it = streams.find(id);
  if (it == streams.end()) {
    const c10::cuda::CUDAGuard guard(device);
    cudaStream_t raw = nullptr;
    C10_CUDA_CHECK(cudaStreamCreateWithFlags(&raw, cudaStreamNonBlocking));
    it = streams.emplace(id, c10::cuda::getStreamFromExternal(raw, device)).first;
  }
  return it->second;
}
}  // namespace
#endif

struct ForkedWork::State {
#ifdef COLON3R_WITH_CUDA
  c10::DeviceIndex device = 0;
  at::cuda::CUDAEvent done;
  bool joined = false;
#endif
};

ForkedWork::ForkedWork() = default;
ForkedWork::ForkedWork(ForkedWork&&) noexcept = default;
ForkedWork& ForkedWork::operator=(ForkedWork&& other) noexcept {
  if (this != &other) {
    (void)Join();
    state_ = std::move(other.state_);
  }
  return *this;
}
ForkedWork::~ForkedWork() { (void)Join(); }
bool ForkedWork::forked() const { return state_ != nullptr; }

Result<ForkedWork> ForkedWork::Launch(const at::Device& device,
                                      const std::function<Status()>& launch) {
  ForkedWork work;
#ifdef COLON3R_WITH_CUDA
  if (device.is_cuda()) {
    try {
      const c10::cuda::CUDAGuard device_guard(device);
      const c10::DeviceIndex index = c10::cuda::current_device();
      const c10::cuda::CUDAStream fork = DedicatedStream(index, "fork", 0);
      at::cuda::CUDAEvent start;
      start.record(c10::cuda::getCurrentCUDAStream(index));
      start.block(fork);
      work.state_ = std::make_unique<State>();
      work.state_->device = index;
      {
        const c10::cuda::CUDAStreamGuard on_fork(fork);
        RETURN_IF_ERROR(launch());
      }
      work.state_->done.record(fork);
      return work;
    } catch (const c10::Error& e) {
      return InternalError(std::string("ForkedWork: ") + e.what_without_backtrace());
    }
  }
#endif
  (void)device;
  RETURN_IF_ERROR(launch());
  return work;
}

Status ForkedWork::Join() noexcept {
#ifdef COLON3R_WITH_CUDA
  if (state_ == nullptr || state_->joined) return OkStatus();
  try {
    // An event never recorded (launch failed) has nothing to wait for: block() is then a no-op.
    state_->done.block(c10::cuda::getCurrentCUDAStream(state_->device));
    state_->joined = true;
  } catch (const c10::Error& e) {
    return InternalError(std::string("ForkedWork: join failed: ") + e.what_without_backtrace());
  }
#endif
  return OkStatus();
}

Status ForkedWork::Wait() noexcept {
#ifdef COLON3R_WITH_CUDA
  if (state_ == nullptr) return OkStatus();
  try {
    state_->done.synchronize();
  } catch (const c10::Error& e) {
    return InternalError(std::string("ForkedWork: wait failed: ") + e.what_without_backtrace());
  }
#endif
  return OkStatus();
}

#ifdef COLON3R_WITH_CUDA
namespace {
// The side streams RunConcurrently has used with autograd on, per device: those whose backward
// work a later join must reach (none while only inference forks, so that the join costs
// nothing then; the streams are the device's, so a join after a training fork also orders any
// inference work queued on them since).
std::mutex g_used_side_streams_mutex;
std::map<int, size_t> g_used_side_streams;

void RecordOn(const at::Tensor& t, const c10::cuda::CUDAStream& stream) {
  if (t.defined() && t.is_cuda() && t.has_storage() && t.storage().data_ptr().get() != nullptr) {
    c10::cuda::CUDACachingAllocator::recordStream(t.storage().data_ptr(), stream);
  }
}

bool Capturing(const c10::cuda::CUDAStream& stream) {
  cudaStreamCaptureStatus status = cudaStreamCaptureStatusNone;
  C10_CUDA_CHECK(cudaStreamIsCapturing(stream.stream(), &status));
  return status == cudaStreamCaptureStatusActive;
}
}  // namespace
#endif

void RunConcurrently(const at::Device& device, const std::vector<std::function<void()>>& branches,
                     const std::vector<at::Tensor>& shared) {
#ifdef COLON3R_WITH_CUDA
  if (device.is_cuda() && branches.size() > 1) {
    const c10::cuda::CUDAGuard device_guard(device);
    const c10::DeviceIndex index = c10::cuda::current_device();
    const c10::cuda::CUDAStream current = c10::cuda::getCurrentCUDAStream(index);
    if (at::GradMode::is_enabled()) {
      const std::lock_guard<std::mutex> lock(g_used_side_streams_mutex);
      size_t& used = g_used_side_streams[index];
      used = std::max(used, branches.size() - 1);
    }
    at::cuda::CUDAEvent fork;
    fork.record(current);
    std::vector<at::cuda::CUDAEvent> joins(branches.size());
    for (size_t i = 1; i < branches.size(); ++i) {
      const c10::cuda::CUDAStream side = SideStream(index, i);
      for (const at::Tensor& t : shared) RecordOn(t, side);
      fork.block(side);
      {
        const c10::cuda::CUDAStreamGuard on_side(side);
        branches[i]();
      }
      joins[i].record(side);
    }
    branches[0]();
    for (size_t i = 1; i < branches.size(); ++i) joins[i].block(current);
    return;
  }
#endif
  (void)device;
  (void)shared;
  for (const auto& branch : branches) branch();
}

void JoinConcurrentBranches(const at::Device& device, const std::vector<at::Tensor>& tensors) {
#ifdef COLON3R_WITH_CUDA
  if (!device.is_cuda()) return;
  const c10::cuda::CUDAGuard device_guard(device);
  const c10::DeviceIndex index = c10::cuda::current_device();
  size_t used = 0;
  {
    const std::lock_guard<std::mutex> lock(g_used_side_streams_mutex);
    const auto it = g_used_side_streams.find(index);
    if (it != g_used_side_streams.end()) used = it->second;
  }
  const c10::cuda::CUDAStream current = c10::cuda::getCurrentCUDAStream(index);
  // A capture may wait only on work it captured: a side stream outside it has nothing of it.
  const bool capturing = Capturing(current);
  for (size_t i = 1; i <= used; ++i) {
    const c10::cuda::CUDAStream side = SideStream(index, i);
    if (capturing && !Capturing(side)) continue;
    at::cuda::CUDAEvent join;
    join.record(side);
    join.block(current);
  }
  for (const at::Tensor& t : tensors) RecordOn(t, current);
#else
  (void)device;
  (void)tensors;
#endif
}

void MarkUsedOnCurrentStream(const std::vector<at::Tensor>& tensors) {
#ifdef COLON3R_WITH_CUDA
  for (const at::Tensor& t : tensors) {
    if (t.defined() && t.is_cuda()) {
      RecordOn(t, c10::cuda::getCurrentCUDAStream(t.device().index()));
    }
  }
#else
  (void)tensors;
#endif
}

void CudaSynchronize() {
#ifdef COLON3R_WITH_CUDA
  if (at::hasCUDA()) c10::cuda::device_synchronize();
#endif
}

void CudaResetPeakMemory() {
#ifdef COLON3R_WITH_CUDA
  if (!at::hasCUDA()) return;
  try {
    c10::cuda::CUDACachingAllocator::resetPeakStats(c10::cuda::current_device());
  } catch (const c10::Error&) {  // the allocator is not initialised: nothing allocated yet
  }
#endif
}

namespace {
// Peak (allocated, reserved) bytes of the current device's caching allocator since the last
// reset; zeros without CUDA or before the first allocation (the allocator is not initialised).
std::pair<int64_t, int64_t> CudaPeaks() {
#ifdef COLON3R_WITH_CUDA
  if (!at::hasCUDA()) return {0, 0};
  try {
    const auto stats =
        c10::cuda::CUDACachingAllocator::getDeviceStats(c10::cuda::current_device());
    return {stats.allocated_bytes[0].peak, stats.reserved_bytes[0].peak};  // [0]: AGGREGATE
  } catch (const c10::Error&) {
    return {0, 0};
  }
#else
  return {0, 0};
#endif
}
}  // namespace

int64_t CudaPeakAllocatedBytes() { return CudaPeaks().first; }

int64_t CudaPeakReservedBytes() { return CudaPeaks().second; }

std::string CudaDeviceName() {
#ifdef COLON3R_WITH_CUDA
  if (!at::hasCUDA()) return "";
  cudaDeviceProp prop;
  if (cudaGetDeviceProperties(&prop, c10::cuda::current_device()) != cudaSuccess) return "";
  return prop.name;
#else
  return "";
#endif
}

struct CudaGraph::Impl {
#ifdef COLON3R_WITH_CUDA
  at::cuda::CUDAGraph graph;
#endif
  bool captured = false;
};

CudaGraph::CudaGraph() : impl_(std::make_unique<Impl>()) {}
CudaGraph::~CudaGraph() = default;
bool CudaGraph::captured() const { return impl_->captured; }

#ifdef COLON3R_WITH_CUDA
namespace {

// The capture stream of captures called from `calling` (see CudaGraph).
c10::cuda::CUDAStream CaptureStream(const c10::cuda::CUDAStream& calling) {
  return DedicatedStream(calling.device_index(), "capture", calling.id());
}

}  // namespace
#endif

Status CudaGraph::Capture(const std::function<Status()>& body, int warmup,
                          const CudaGraph* share_pool_with) {
#ifdef COLON3R_WITH_CUDA
  if (!at::hasCUDA()) return UnavailableError("CUDA graph: no CUDA device");
  if (impl_->captured) return FailedPreconditionError("CUDA graph: already captured");
  if (share_pool_with != nullptr && !share_pool_with->captured()) {
    return FailedPreconditionError("CUDA graph: the graph whose pool to share is not captured");
  }
  if (warmup > 0) RETURN_IF_ERROR(RunOnSideStream(body, warmup));
  try {
    c10::cuda::device_synchronize();
    auto pool = share_pool_with != nullptr ? share_pool_with->impl_->graph.pool()
                                           : decltype(impl_->graph.pool()){0, 0};
    c10::cuda::CUDAStream stream = CaptureStream(c10::cuda::getCurrentCUDAStream());
    {
      c10::cuda::CUDAStreamGuard guard(stream);
#if COLON3R_TORCH_AT_LEAST(2, 0)
      // Thread-local capture mode: other threads of the process (DDS, logging) may call CUDA.
      impl_->graph.capture_begin(pool, cudaStreamCaptureModeThreadLocal);
#else
      // LibTorch 1.13 captures in the global mode only: a CUDA call of another thread during
      // the capture fails it (reported below as an error of the capture).
      impl_->graph.capture_begin(pool);
#endif
      Status status;
      try {
        status = body();
      } catch (const c10::Error& e) {
        status = InternalError(std::string("CUDA graph capture failed: ") +
                               e.what_without_backtrace());
      }
      // The capture ends on the stream it began on (this guard's), also after the body failed:
      // CUDA then leaves capture mode and the process can go on eagerly (a caller's fallback).
      // Ending it after the guard (in a handler below) failed LibTorch's same-stream check and
      // left the stream capturing, so that every later CUDA call of the thread failed too.
      try {
        impl_->graph.capture_end();
      } catch (const c10::Error& e) {
        // An invalidated capture (a sync in the body) reports here; the body's error says why.
        if (status.ok()) {
          status = InternalError(std::string("CUDA graph capture failed: ") +
                                 e.what_without_backtrace());
        }
      }
      RETURN_IF_ERROR(status);
    }
    c10::cuda::device_synchronize();
    impl_->captured = true;
    return OkStatus();
  } catch (const c10::Error& e) {
    return InternalError(std::string("CUDA graph capture failed: ") + e.what_without_backtrace());
  }
#else
  (void)body;
  (void)warmup;
  (void)share_pool_with;
  return UnavailableError("CUDA graph: this build has no CUDA");
#endif
}

Status RunOnSideStream(const std::function<Status()>& fn, int times) {
#ifdef COLON3R_WITH_CUDA
  if (!at::hasCUDA()) return UnavailableError("RunOnSideStream: no CUDA device");
  try {
    c10::cuda::device_synchronize();
    c10::cuda::CUDAStream stream = c10::cuda::getStreamFromPool();
    c10::cuda::CUDAStreamGuard guard(stream);
    for (int i = 0; i < times; ++i) RETURN_IF_ERROR(fn());
    stream.synchronize();
    return OkStatus();
  } catch (const c10::Error& e) {
    return InternalError(std::string("RunOnSideStream: ") + e.what_without_backtrace());
  }
#else
  (void)fn;
  (void)times;
  return UnavailableError("RunOnSideStream: this build has no CUDA");
#endif
}

Status CudaGraph::Replay() {
  if (!impl_->captured) return FailedPreconditionError("CUDA graph: replay before capture");
#ifdef COLON3R_WITH_CUDA
  try {
    impl_->graph.replay();
    return OkStatus();
  } catch (const c10::Error& e) {
    return InternalError(std::string("CUDA graph replay failed: ") + e.what_without_backtrace());
  }
#else
  return UnavailableError("CUDA graph: this build has no CUDA");
#endif
}

}  // namespace colon3r
