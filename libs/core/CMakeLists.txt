# colon3r::core — Status/Result, CHECK, logging, configuration, flags, atomic files, safetensors,
# the fast paths' environment switches,
# total reads of outside JSON (json_fields.hpp).
# No LibTorch: everything that needs at::Tensor lives in colon3r::tensor.
colon3r_add_library(core
  SOURCES src/status.cpp src/check.cpp src/logging.cpp src/config.cpp src/flags.cpp
          src/file_util.cpp src/json_fields.cpp src/safetensors.cpp src/cpu_kernels.cpp src/switches.cpp
  PUBLIC_DEPS colon3r::idl_proto spdlog::spdlog protobuf::libprotobuf
              nlohmann_json::nlohmann_json)  # json_fields.hpp

# colon3r::testing — gtest matchers for Status / Result (tests only).
if(COLON3R_BUILD_TESTS)
  add_library(colon3r_testing INTERFACE)
  add_library(colon3r::testing ALIAS colon3r_testing)
  target_include_directories(colon3r_testing INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/testing)
  target_link_libraries(colon3r_testing INTERFACE colon3r::core GTest::gmock)
endif()
