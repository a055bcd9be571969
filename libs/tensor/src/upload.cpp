#include "colon3r/tensor/upload.hpp"

namespace colon3r {

at::Tensor UploadAsync(const at::Tensor& t, const at::Device& device) {
  if (!t.defined() || !t.is_cpu() || !device.is_cuda()) return t.defined() ? t.to(device) : t;
  const at::Tensor staged = t.is_pinned() ? t : t.pin_memory();
  return staged.to(device, /*non_blocking=*/true);
}

}  // namespace colon3r
