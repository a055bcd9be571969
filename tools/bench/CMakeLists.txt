# Micro-benchmarks: small executables printing a table (not part of the test suite).
if(TARGET colon3r::data)
  add_executable(simulator_bench simulator_bench.cpp)
  target_link_libraries(simulator_bench PRIVATE colon3r::flags colon3r::data)
  set_target_properties(simulator_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endif()
