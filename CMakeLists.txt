cmake_minimum_required(VERSION 3.18)
project(colon3r VERSION 0.1.0 LANGUAGES C CXX)

# Colon3R: monocular colonoscopic 3D reconstruction (VGGT adapted by a reliability-gated
# teacher-student). One build for the libraries, the services, the `colon3r` CLI and the tests.

option(COLON3R_BUILD_TESTS "Build the GoogleTest suites" ON)
option(COLON3R_WERROR "Treat warnings as errors (CI turns this on)" OFF)
set(COLON3R_CUDA "AUTO" CACHE STRING "Build CUDA code: AUTO (when LibTorch has CUDA and nvcc exists), ON, OFF")
set_property(CACHE COLON3R_CUDA PROPERTY STRINGS AUTO ON OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

find_program(COLON3R_CCACHE ccache)
if(COLON3R_CCACHE)
  set(CMAKE_C_COMPILER_LAUNCHER ${COLON3R_CCACHE})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${COLON3R_CCACHE})
  set(CMAKE_CUDA_COMPILER_LAUNCHER ${COLON3R_CCACHE})
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(Colon3rDependencies)
include(Colon3rHelpers)

if(COLON3R_BUILD_TESTS)
  enable_testing()
endif()

add_subdirectory(idl)
add_subdirectory(libs/core)
add_subdirectory(libs/tensor)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/libs/geometry/CMakeLists.txt)
  add_subdirectory(libs/geometry)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/libs/metrics/CMakeLists.txt)
  add_subdirectory(libs/metrics)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/libs/model/CMakeLists.txt)
  add_subdirectory(libs/model)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/libs/training/CMakeLists.txt)
  add_subdirectory(libs/training)
endif()
add_subdirectory(services)
add_subdirectory(tools)
if(COLON3R_BUILD_TESTS)
  add_subdirectory(tests)
endif()

message(STATUS "Colon3R ${PROJECT_VERSION}: LibTorch ${Torch_VERSION}, CUDA ${COLON3R_WITH_CUDA}, "
               "CycloneDDS ${CycloneDDS_FOUND}, OpenCV ${OpenCV_FOUND}, tests ${COLON3R_BUILD_TESTS}")
