# The CUDA code compiled where it cannot run. A CPU build (Debian's LibTorch) leaves out the fused
# kernel and the COLON3R_WITH_CUDA branches of the host code, so a change to them would first be
# compiled on the GPU machine, whose calls are few and short: a build error there costs the call.
# When nvcc is on PATH and the LibTorch headers include c10/cuda (Debian's do), this target
# compiles them here too into objects that nothing links (the host files at -O0, without
# _FORTIFY_SOURCE, which needs optimisation):
#   - libs/model/src/qk_norm_rope.cu with nvcc (sm_90, as the GPU build);
#   - libs/tensor/src/torch_compat.cpp and libs/model/src/layers.cpp with COLON3R_WITH_CUDA=1,
#     under the tree's warnings (and -Werror where it is on).
# Debian's libtorch-dev ships c10/cuda/CUDAMacros.h without the header its CMake build generates
# beside it (c10/cuda/impl/cuda_cmake_macros.h, one macro: the c10_cuda library is shared); the
# build directory supplies that one line. COLON3R_CUDA_COMPILE_CHECK=OFF turns the target off;
# sanitizer and fuzzing builds leave it out (nvcc does not take -fsanitize).
option(COLON3R_CUDA_COMPILE_CHECK "Compile the CUDA code in a CPU build (objects not linked)" ON)

set(COLON3R_CUDA_CHECKED OFF)
if(COLON3R_CUDA_COMPILE_CHECK AND NOT COLON3R_WITH_CUDA AND NOT COLON3R_CUDA STREQUAL "OFF"
   AND NOT COLON3R_SANITIZE AND NOT COLON3R_FUZZ AND CMAKE_CUDA_COMPILER
   AND EXISTS "${_torch_include}/c10/cuda/CUDAStream.h"
   AND EXISTS "${_torch_include}/ATen/cuda/CUDAGraph.h")
  find_package(CUDAToolkit QUIET)
  if(CUDAToolkit_FOUND)
    set(COLON3R_CUDA_CHECKED ON)
  endif()
endif()

if(COLON3R_CUDA_CHECKED)
  if(NOT CMAKE_CUDA_ARCHITECTURES)
    set(CMAKE_CUDA_ARCHITECTURES 90)
  endif()
  enable_language(CUDA)
  set(CMAKE_CUDA_STANDARD 17)

  set(_cuda_shim ${CMAKE_BINARY_DIR}/cuda-check-shim)
  if(NOT EXISTS "${_torch_include}/c10/cuda/impl/cuda_cmake_macros.h")
    file(WRITE ${_cuda_shim}/c10/cuda/impl/cuda_cmake_macros.h
         "#pragma once\n#define C10_CUDA_BUILD_SHARED_LIBS\n")
  endif()

  add_library(colon3r_cuda_check_device OBJECT ${PROJECT_SOURCE_DIR}/libs/model/src/qk_norm_rope.cu)

  add_library(colon3r_cuda_check_host OBJECT ${PROJECT_SOURCE_DIR}/libs/tensor/src/torch_compat.cpp
                                             ${PROJECT_SOURCE_DIR}/libs/model/src/layers.cpp)
  target_link_libraries(colon3r_cuda_check_host PRIVATE colon3r::flags colon3r::model)
  target_include_directories(colon3r_cuda_check_host SYSTEM PRIVATE ${_cuda_shim}
                             ${CUDAToolkit_INCLUDE_DIRS})
  target_include_directories(colon3r_cuda_check_host PRIVATE
                             ${PROJECT_SOURCE_DIR}/libs/model/src)
  target_compile_definitions(colon3r_cuda_check_host PRIVATE COLON3R_WITH_CUDA=1)
  target_compile_options(colon3r_cuda_check_host PRIVATE -O0 -g0 -U_FORTIFY_SOURCE)
  message(STATUS "CUDA compile check: the fused kernel and the CUDA branches of the host code "
                 "are compiled (not linked) with ${CMAKE_CUDA_COMPILER}; "
                 "-DCOLON3R_CUDA_COMPILE_CHECK=OFF leaves them out")
endif()
