# colon3r::tensor — the LibTorch bridge: at::Tensor <-> safetensors, version compatibility.
colon3r_add_library(tensor
  SOURCES src/tensor_io.cpp src/torch_compat.cpp
  PUBLIC_DEPS colon3r::core ${TORCH_LIBRARIES})
