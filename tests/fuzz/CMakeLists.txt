# Fuzz targets (fuzz_target.hpp). COLON3R_FUZZ=ON (clang only, tools/fuzz.sh): one libFuzzer
# executable per target, bin/fuzz_<name>. Always: one replay binary, tests/fuzz_replay, with every
# target, and the ctest cases that run it:
#   fuzz.seeds            every target accepts each of its valid seeds (made by our writers)
#   fuzz.<name>.corpus    regressions/<name>/* (inputs that once crashed or hung a parser, and
#                         hand-made hostile files) all run through without a crash, each refused
#                         with an error
#   state_file            a resumable state file (trainer, gate) read back and restored
#   service_inputs        the JSON a service takes from other processes and from its own logs
set(_fuzz_targets safetensors image avi c3vd simcol3d config)
set(_fuzz_deps colon3r::core colon3r::data colon3r::idl_proto)
set(_fuzz_includes ${PROJECT_SOURCE_DIR}/libs/data/src)
if(TARGET colon3r::adaptation)
  list(APPEND _fuzz_targets state_file)
  set(_fuzz_deps_state_file colon3r::adaptation)  # LibTorch: only the targets that need it link it
endif()
if(TARGET colon3r::transport)  # dds_messages reads the transport's private C samples (wire.hpp)
  list(APPEND _fuzz_targets dds_messages)
  list(APPEND _fuzz_deps colon3r::transport colon3r_transport_idl CycloneDDS::ddsc)
  list(APPEND _fuzz_includes ${PROJECT_SOURCE_DIR}/libs/transport/src)
endif()
if(TARGET colon3r::service_runtime)
  list(APPEND _fuzz_targets service_inputs)
  set(_fuzz_deps_service_inputs colon3r::service_runtime)
endif()

add_executable(fuzz_replay fuzz_replay.cpp fuzz_support.cpp)
foreach(t ${_fuzz_targets})
  target_sources(fuzz_replay PRIVATE ${t}_fuzz.cpp)
  target_link_libraries(fuzz_replay PRIVATE ${_fuzz_deps_${t}})
endforeach()
target_link_libraries(fuzz_replay PRIVATE colon3r::flags ${_fuzz_deps})
target_include_directories(fuzz_replay PRIVATE ${_fuzz_includes})
target_compile_definitions(fuzz_replay PRIVATE COLON3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(fuzz_replay PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)

add_test(NAME fuzz.seeds COMMAND fuzz_replay --check-seeds)
foreach(t ${_fuzz_targets})
  set(_dir ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
  if(IS_DIRECTORY ${_dir})
    add_test(NAME fuzz.${t}.corpus COMMAND fuzz_replay ${t} --expect-refused ${_dir})
  endif()
endforeach()
set_tests_properties(fuzz.seeds PROPERTIES ENVIRONMENT "COLON3R_LOG_LEVEL=warn")

if(COLON3R_FUZZ)
  foreach(t ${_fuzz_targets})
    add_executable(fuzz_${t} ${t}_fuzz.cpp fuzz_support.cpp)
    target_link_libraries(fuzz_${t} PRIVATE colon3r::flags ${_fuzz_deps} ${_fuzz_deps_${t}})
    target_include_directories(fuzz_${t} PRIVATE ${_fuzz_includes})
    target_compile_definitions(fuzz_${t} PRIVATE COLON3R_LIBFUZZER=1
                                                 COLON3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    set_target_properties(fuzz_${t} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
  endforeach()
endif()
