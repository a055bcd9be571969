# colon3r::reliability — the hierarchical quasi-rigid reliability w = w_seq * w_pair * w_pix of
# METHOD.md §5 (Eqs. 8-11), computed from teacher and student predictions, without gradient.
colon3r_add_library(reliability
  SOURCES src/options.cpp src/reliability.cpp src/pixel_terms.cpp src/image_quality.cpp
          src/tensor_checks.cpp src/pair_pixels.cpp
  PUBLIC_DEPS colon3r::geometry colon3r::core)
# The one-pass pixel terms as a CUDA kernel (pair_pixels.hpp; CUDA tensors). Its own object
# library, so that nvcc sees none of LibTorch's interface flags. No fused multiply-add: + - * /
# and sqrt then round as on the CPU (IEEE, as g++'s x86-64 code), so the kernel and the CPU loop
# differ only by the last bits of exp / pow and a mask decided by a tie stays the same on both.
if(COLON3R_WITH_CUDA)
  add_library(colon3r_reliability_cuda OBJECT src/pair_pixels_cuda.cu)
  target_compile_options(colon3r_reliability_cuda PRIVATE --fmad=false)
  target_sources(colon3r_reliability PRIVATE $<TARGET_OBJECTS:colon3r_reliability_cuda>)
endif()
