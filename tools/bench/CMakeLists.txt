# Micro-benchmarks: small executables printing a table (not part of the test suite).
if(TARGET colon3r::data)
  add_executable(simulator_bench simulator_bench.cpp)
  target_link_libraries(simulator_bench PRIVATE colon3r::flags colon3r::data)
  set_target_properties(simulator_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endif()

# Colon3R messages over DDS between two processes, per Cyclone profile (SERVICES.md §5);
# tools/bench/run_transport_bench.sh runs it beside ddsperf.
if(TARGET colon3r::transport)
  add_executable(transport_bench transport_bench.cpp)
  target_link_libraries(transport_bench PRIVATE colon3r::flags colon3r::transport colon3r::core)
  target_compile_definitions(transport_bench PRIVATE COLON3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  set_target_properties(transport_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endif()

# Live path latency (capture -> window -> prediction -> map update) over a video played at its real
# frame rate; tests/CMakeLists.txt runs it once as a smoke test (the numbers belong to the bench).
if(TARGET colon3r::mapping)
  add_executable(live_latency live_latency.cpp)
  target_link_libraries(live_latency PRIVATE colon3r::flags colon3r::mapping colon3r::data
                        colon3r::model colon3r::tensor colon3r::core nlohmann_json::nlohmann_json)
  set_target_properties(live_latency PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endif()

# A Kineto trace of VGGT forwards or of the reliability on CUDA (tools/gpu/trace_summary.py
# summarises it); built only
# where asked for (tools/gpu/session.sh step `profile`), as LibTorch's profiler API is internal.
if(TARGET colon3r::model)
  add_executable(vggt_profile EXCLUDE_FROM_ALL vggt_profile.cpp)
  target_link_libraries(vggt_profile PRIVATE colon3r::flags colon3r::model colon3r::reliability
                        colon3r::tensor colon3r::core)
  set_target_properties(vggt_profile PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endif()
