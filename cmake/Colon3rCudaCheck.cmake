# The CUDA code compiled where it cannot run. A CPU build (Debian's LibTorch) leaves out the fused
# kernel and the COLON3R_WITH_CUDA branches of the host code, so a change to them would first be
# compiled on the GPU machine, whose calls are few and short: a build error there costs the call.
# Where Colon3rDependencies.cmake found it possible (COLON3R_CUDA_CHECK), these targets compile
# them here too, into objects that nothing links:
#   - libs/model/src/qk_norm_rope.cu, upsample_nhwc.cu, nhwc_epilogue.cu and
#     libs/reliability/src/pair_pixels_cuda.cu
#     with nvcc (sm_90, as the GPU build);
#   - torch_compat.cpp, layers.cpp, dpt_head.cpp and pair_pixels.cpp (the CUDA branches beyond
#     cmd_info's one string) with COLON3R_WITH_CUDA=1 under the tree's warnings (and -Werror where
#     it is on), at -O0 without _FORTIFY_SOURCE (which needs optimisation).
# -DCOLON3R_CUDA_COMPILE_CHECK=OFF leaves them out.
if(NOT COLON3R_CUDA_CHECK)
  return()
endif()
add_library(colon3r_cuda_check_device OBJECT ${PROJECT_SOURCE_DIR}/libs/model/src/qk_norm_rope.cu
                                             ${PROJECT_SOURCE_DIR}/libs/model/src/upsample_nhwc.cu
                                             ${PROJECT_SOURCE_DIR}/libs/model/src/nhwc_epilogue.cu
                                             ${PROJECT_SOURCE_DIR}/libs/reliability/src/pair_pixels_cuda.cu)
add_library(colon3r_cuda_check_host OBJECT ${PROJECT_SOURCE_DIR}/libs/tensor/src/torch_compat.cpp
                                           ${PROJECT_SOURCE_DIR}/libs/model/src/layers.cpp
                                           ${PROJECT_SOURCE_DIR}/libs/model/src/dpt_head.cpp
                                           ${PROJECT_SOURCE_DIR}/libs/reliability/src/pair_pixels.cpp)
target_link_libraries(colon3r_cuda_check_host PRIVATE colon3r::flags colon3r::model
                                                      colon3r::reliability)
target_include_directories(colon3r_cuda_check_host SYSTEM PRIVATE ${COLON3R_CUDA_CHECK_INCLUDES})
target_compile_definitions(colon3r_cuda_check_host PRIVATE COLON3R_WITH_CUDA=1)
target_compile_options(colon3r_cuda_check_host PRIVATE -O0 -g0 -U_FORTIFY_SOURCE)
message(STATUS "CUDA compile check: the fused kernel and the CUDA branches of the host code are "
               "compiled (not linked) with ${CMAKE_CUDA_COMPILER}; "
               "-DCOLON3R_CUDA_COMPILE_CHECK=OFF leaves them out")
