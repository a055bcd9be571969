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

# Cyclone DDS serves the transport library (a later issue); until it exists the build only reports
# whether it is present. OpenCV is the image/video layer of colon3r::data.
find_package(CycloneDDS QUIET)
# COLON3R_REQUIRE_OPENCV=OFF (the GPU machine, which has no OpenCV and whose Debian closure of
# imgcodecs + videoio, ~230 MiB with GDAL and FFmpeg, exceeds what can be carried there) builds
# everything but the data layer and what depends on it (pipeline, data commands, their tests).
option(COLON3R_REQUIRE_OPENCV "Fail when OpenCV is missing (else skip colon3r::data and its users)" ON)
if(COLON3R_REQUIRE_OPENCV)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
else()
  find_package(OpenCV QUIET COMPONENTS core imgproc imgcodecs videoio)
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
if(COLON3R_WITH_CUDA)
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
