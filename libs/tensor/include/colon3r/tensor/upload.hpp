#pragma once
// A host tensor's copy on a device without waiting for the device. LibTorch's plain
// t.to(cuda) synchronises the stream after the copy (its source is pageable memory): every
// upload in the middle of queued GPU work stalls the host until that work is done, like a read.
// Staged through pinned memory (LibTorch's caching host allocator, which keeps the block until
// the copy has run) the copy is queued on the current stream like a kernel.
#include <ATen/ATen.h>

namespace colon3r {

// t on `device`: a non-blocking copy through pinned memory from the CPU to a CUDA device; t.to()
// otherwise (already there: t itself). Values and dtype are t's. A `t` that is already pinned is
// copied from directly: it must not change until the stream has run the copy.
at::Tensor UploadAsync(const at::Tensor& t, const at::Device& device);

}  // namespace colon3r
