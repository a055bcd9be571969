# Every third-party package of the build is found here, once.
find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Protobuf REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(spdlog REQUIRED)

# LibTorch: Debian's 1.13 (CPU) or the 2.x of a Python torch package (CUDA). Its CMake config
# injects -D_GLIBCXX_USE_CXX11_ABI into CMAKE_CXX_FLAGS; everything links one ABI.
find_package(Torch REQUIRED)
if(TORCH_CXX_FLAGS)
  set(CMAKE_CXX_FLAGS "${CMAKE_CXX_FLAGS} ${TORCH_CXX_FLAGS}")
endif()
# LibTorch 2.x wheels bundle their own fmt (v11+) in torch/include, which comes before the system
# include directory and breaks spdlog built against the system fmt. A directory holding only a
# link to the system fmt headers, put first on every include path, restores the right one.
list(GET TORCH_INCLUDE_DIRS 0 _torch_include)
if(EXISTS "${_torch_include}/fmt/core.h")
  find_package(fmt REQUIRED)
  find_path(COLON3R_SYSTEM_FMT_DIR fmt/core.h PATHS /usr/include NO_DEFAULT_PATH)
  set(_shim ${CMAKE_BINARY_DIR}/fmt-shim)
  file(MAKE_DIRECTORY ${_shim})
  file(CREATE_LINK ${COLON3R_SYSTEM_FMT_DIR}/fmt ${_shim}/fmt SYMBOLIC)
  include_directories(BEFORE SYSTEM ${_shim})
  message(STATUS "LibTorch bundles fmt: using the system fmt of ${COLON3R_SYSTEM_FMT_DIR} first")
endif()
# The same for protobuf: the wheels also ship (older) google/protobuf headers, which shadow the
# headers of the protobuf whose protoc generated idl/ (PROTOBUF_LONGLONG / EnsureSpace errors).
if(EXISTS "${_torch_include}/google/protobuf/message.h")
  list(GET Protobuf_INCLUDE_DIRS 0 _protobuf_include)
  set(_shim ${CMAKE_BINARY_DIR}/protobuf-shim)
  file(MAKE_DIRECTORY ${_shim}/google)
  file(CREATE_LINK ${_protobuf_include}/google/protobuf ${_shim}/google/protobuf SYMBOLIC)
  include_directories(BEFORE SYSTEM ${_shim})
  message(STATUS "LibTorch bundles protobuf headers: using those of ${_protobuf_include} first")
endif()

# Cyclone DDS 0.10 (CycloneDDS::ddsc, idlc and its idlc_generate function): colon3r::transport and
# every service. xxHash (header-only, XXH_INLINE_ALL): the XXH3-64 checksums of weight chunks.
find_package(CycloneDDS REQUIRED)
find_path(COLON3R_XXHASH_INCLUDE_DIR xxhash.h)
if(NOT COLON3R_XXHASH_INCLUDE_DIR)
  message(FATAL_ERROR "xxhash.h not found: install libxxhash-dev (tools/setup.sh)")
endif()

# nanoflann (header-only k-d trees; Debian's libnanoflann-dev ships the CMake config with the
# nanoflann::nanoflann target): the exact nearest neighbours of the map metrics (chamfer, coverage).
find_package(nanoflann CONFIG QUIET)
if(NOT TARGET nanoflann::nanoflann)
  message(FATAL_ERROR "nanoflann not found: install libnanoflann-dev (tools/setup.sh)")
endif()

# cpp-httplib 0.11 (Debian's compiled libcpp-httplib, no CMake config): the gate's dashboard. The
# library was built with OpenSSL, zlib and brotli support, and those macros change its classes'
# layout, so every includer must define them too (its pkg-config Cflags); hence their headers.
find_path(COLON3R_HTTPLIB_INCLUDE_DIR httplib.h)
find_library(COLON3R_HTTPLIB_LIBRARY cpp-httplib)
find_path(COLON3R_OPENSSL_INCLUDE_DIR openssl/ssl.h)
find_path(COLON3R_OPENSSL_CONF_DIR openssl/configuration.h PATH_SUFFIXES x86_64-linux-gnu)
find_path(COLON3R_BROTLI_INCLUDE_DIR brotli/decode.h)
foreach(_v HTTPLIB_INCLUDE_DIR HTTPLIB_LIBRARY OPENSSL_INCLUDE_DIR OPENSSL_CONF_DIR BROTLI_INCLUDE_DIR)
  if(NOT COLON3R_${_v})
    message(FATAL_ERROR "cpp-httplib not usable (COLON3R_${_v} not found): install "
                        "libcpp-httplib-dev, libssl-dev and libbrotli-dev (tools/setup.sh)")
  endif()
endforeach()
add_library(colon3r_httplib INTERFACE)
target_include_directories(colon3r_httplib SYSTEM INTERFACE ${COLON3R_HTTPLIB_INCLUDE_DIR}
  ${COLON3R_OPENSSL_INCLUDE_DIR} ${COLON3R_OPENSSL_CONF_DIR} ${COLON3R_BROTLI_INCLUDE_DIR})
target_compile_definitions(colon3r_httplib INTERFACE CPPHTTPLIB_OPENSSL_SUPPORT
  CPPHTTPLIB_ZLIB_SUPPORT CPPHTTPLIB_BROTLI_SUPPORT)
target_link_libraries(colon3r_httplib INTERFACE ${COLON3R_HTTPLIB_LIBRARY} ZLIB::ZLIB Threads::Threads)
add_library(httplib::httplib ALIAS colon3r_httplib)

# Images: colon3r::data decodes and encodes PNG, TIFF and JPEG itself (libpng, libtiff, libjpeg) and
# uses OpenCV only for cv::Mat and imgproc. Video containers other than the MJPG AVI that
# colon3r::data reads and writes natively go through OpenCV's videoio when it is there
# (COLON3R_HAVE_VIDEOIO). Debian's imgcodecs / videoio pull in GDAL, GDCM, OpenEXR, FFmpeg and
# GStreamer (~230 MiB), which cannot be carried to the GPU machine; core + imgproc are 14 MiB.
find_package(PNG REQUIRED)
find_package(TIFF REQUIRED)
find_package(JPEG REQUIRED)
# jpeglib.h includes jconfig.h, which Debian keeps in the multiarch folder (include/<arch>): a
# compiler default here, not where the GPU build's unpacked packages are.
find_path(COLON3R_JCONFIG_DIR jconfig.h HINTS ${JPEG_INCLUDE_DIRS})
if(NOT COLON3R_JCONFIG_DIR)
  message(FATAL_ERROR "jconfig.h of libjpeg not found (jpeglib.h in ${JPEG_INCLUDE_DIRS})")
endif()
find_package(OpenCV QUIET COMPONENTS core imgproc OPTIONAL_COMPONENTS videoio)
if(NOT OpenCV_FOUND)
  # No OpenCVConfig.cmake (the GPU machine, where only the core and imgproc packages are unpacked:
  # Debian's config lists every module and refuses when one is missing): find the two libraries.
  find_path(COLON3R_OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4)
  find_library(COLON3R_OPENCV_CORE opencv_core)
  find_library(COLON3R_OPENCV_IMGPROC opencv_imgproc)
  if(NOT COLON3R_OPENCV_INCLUDE_DIR OR NOT COLON3R_OPENCV_CORE OR NOT COLON3R_OPENCV_IMGPROC)
    message(FATAL_ERROR "OpenCV core + imgproc not found (headers '${COLON3R_OPENCV_INCLUDE_DIR}', "
                        "core '${COLON3R_OPENCV_CORE}', imgproc '${COLON3R_OPENCV_IMGPROC}'): "
                        "install libopencv-core-dev and libopencv-imgproc-dev (tools/setup.sh)")
  endif()
  add_library(opencv_core SHARED IMPORTED)
  set_target_properties(opencv_core PROPERTIES IMPORTED_LOCATION ${COLON3R_OPENCV_CORE}
                        INTERFACE_INCLUDE_DIRECTORIES ${COLON3R_OPENCV_INCLUDE_DIR})
  add_library(opencv_imgproc SHARED IMPORTED)
  set_target_properties(opencv_imgproc PROPERTIES IMPORTED_LOCATION ${COLON3R_OPENCV_IMGPROC}
                        INTERFACE_LINK_LIBRARIES opencv_core)
  set(OpenCV_LIBS opencv_core opencv_imgproc)
  set(OpenCV_INCLUDE_DIRS ${COLON3R_OPENCV_INCLUDE_DIR})
  set(OpenCV_FOUND TRUE)
  set(OpenCV_VERSION "(core + imgproc at ${COLON3R_OPENCV_CORE})")
endif()
set(COLON3R_HAVE_VIDEOIO OFF)
if(TARGET opencv_videoio)
  set(COLON3R_HAVE_VIDEOIO ON)
endif()

# The map (colon3r::mapping): tinygltf writes map.glb (Debian ships it as a shared library with a
# CMake config); Open3D's scalable TSDF + marching cubes gives the surface. Both are optional: the
# GPU machine has neither, and the map is then written without map.glb / without a surface.
find_package(TinyGLTF QUIET)
set(COLON3R_HAVE_TINYGLTF OFF)
if(TARGET TinyGLTF::TinyGLTF)
  set(COLON3R_HAVE_TINYGLTF ON)
endif()
find_package(Open3D QUIET)
set(COLON3R_HAVE_OPEN3D OFF)
if(TARGET Open3D::Open3D)
  set(COLON3R_HAVE_OPEN3D ON)
endif()

set(COLON3R_WITH_CUDA OFF)
if(NOT COLON3R_CUDA STREQUAL "OFF")
  set(_torch_cuda OFF)
  if(TARGET torch_cuda OR CAFFE2_USE_CUDA OR TORCH_CUDA_LIBRARIES)
    set(_torch_cuda ON)
  endif()
  include(CheckLanguage)
  check_language(CUDA)
  if(_torch_cuda AND CMAKE_CUDA_COMPILER)
    set(COLON3R_WITH_CUDA ON)
  elseif(COLON3R_CUDA STREQUAL "ON")
    message(FATAL_ERROR "COLON3R_CUDA=ON but LibTorch has CUDA=${_torch_cuda} and nvcc='${CMAKE_CUDA_COMPILER}'")
  endif()
endif()
# A CPU build still compiles the CUDA code when it can (cmake/Colon3rCudaCheck.cmake says why):
# nvcc found, LibTorch's headers with c10/cuda (Debian's), no sanitizer (nvcc takes no -fsanitize).
option(COLON3R_CUDA_COMPILE_CHECK "Compile the CUDA code in a CPU build (objects not linked)" ON)
set(COLON3R_CUDA_CHECK OFF)
if(NOT COLON3R_WITH_CUDA AND COLON3R_CUDA_COMPILE_CHECK AND NOT COLON3R_CUDA STREQUAL "OFF"
   AND CMAKE_CUDA_COMPILER AND NOT COLON3R_SANITIZE AND NOT COLON3R_FUZZ
   AND EXISTS "${_torch_include}/c10/cuda/CUDAStream.h"
   AND EXISTS "${_torch_include}/ATen/cuda/CUDAGraph.h")
  find_package(CUDAToolkit QUIET)
  set(COLON3R_CUDA_CHECK ${CUDAToolkit_FOUND})
endif()
if(COLON3R_CUDA_CHECK)
  # Debian's libtorch-dev ships c10/cuda/CUDAMacros.h without the header its CMake build
  # generates beside it (one macro: the c10_cuda library is shared); a shim supplies that line.
  set(COLON3R_CUDA_CHECK_INCLUDES ${CUDAToolkit_INCLUDE_DIRS})
  if(NOT EXISTS "${_torch_include}/c10/cuda/impl/cuda_cmake_macros.h")
    set(_shim ${CMAKE_BINARY_DIR}/cuda-check-shim)
    file(WRITE ${_shim}/c10/cuda/impl/cuda_cmake_macros.h
         "#pragma once\n#define C10_CUDA_BUILD_SHARED_LIBS\n")
    list(APPEND COLON3R_CUDA_CHECK_INCLUDES ${_shim})
  endif()
endif()
if(COLON3R_WITH_CUDA OR COLON3R_CUDA_CHECK)
  if(NOT CMAKE_CUDA_ARCHITECTURES)
    set(CMAKE_CUDA_ARCHITECTURES 90)  # H100 / H200 (sm_90)
  endif()
  enable_language(CUDA)
  set(CMAKE_CUDA_STANDARD 17)
endif()

if(COLON3R_BUILD_TESTS)
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()
