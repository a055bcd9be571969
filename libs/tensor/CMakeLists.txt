# colon3r::tensor — the LibTorch bridge: at::Tensor <-> safetensors, version compatibility.
colon3r_add_library(tensor
  SOURCES src/deferred_reads.cpp src/kineto_trace.cpp src/medians.cpp src/op_census.cpp
          src/tensor_io.cpp src/torch_compat.cpp src/upload.cpp
  PUBLIC_DEPS colon3r::core ${TORCH_LIBRARIES})
if(COLON3R_WITH_CUDA)
  # torch_compat's CUDA helpers (peak memory, device name) use the CUDA runtime API directly.
  find_package(CUDAToolkit REQUIRED)
  target_link_libraries(colon3r_tensor PUBLIC CUDA::cudart)
endif()
