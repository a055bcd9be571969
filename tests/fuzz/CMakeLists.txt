# Fuzz targets (fuzz_target.hpp). COLON3R_FUZZ=ON (clang only, tools/fuzz.sh): one libFuzzer
# executable per target, bin/fuzz_<name>. Always: two replay binaries with the ctest cases that run
# them, split by what they link so that the sanitizer stage of CI can build the first alone:
#   tests/fuzz_replay        the parsers of outside files and messages (core, data, transport)
#   tests/fuzz_replay_stack  the targets that link the model stack (LibTorch kernels, adaptation,
#                            the services' runtime): state_file (a resumable state file of the
#                            trainer or the gate, read back and restored) and service_inputs (the
#                            JSON a service takes from other processes and from its own logs)
# Tests (prefix fuzz. for the first binary, fuzz_stack. for the second):
#   <prefix>.seeds           every target accepts each of its valid seeds (our writers')
#   <prefix>.<name>.corpus   regressions/<name>/* (inputs that once crashed or hung a parser, and
#                            hand-made hostile files) all run through without a crash, each refused
#                            with an error
set(_fuzz_targets safetensors image avi c3vd simcol3d config)
set(_fuzz_deps colon3r::core colon3r::data colon3r::idl_proto)
set(_fuzz_includes ${PROJECT_SOURCE_DIR}/libs/data/src)
if(TARGET colon3r::transport)  # dds_messages reads the transport's private C samples (wire.hpp)
  list(APPEND _fuzz_targets dds_messages)
  list(APPEND _fuzz_deps colon3r::transport colon3r_transport_idl CycloneDDS::ddsc)
  list(APPEND _fuzz_includes ${PROJECT_SOURCE_DIR}/libs/transport/src)
endif()
set(_fuzz_stack_targets)
if(TARGET colon3r::adaptation)
  list(APPEND _fuzz_stack_targets state_file)
  set(_fuzz_deps_state_file colon3r::adaptation)
endif()
if(TARGET colon3r::service_runtime)
  list(APPEND _fuzz_stack_targets service_inputs)
  set(_fuzz_deps_service_inputs colon3r::service_runtime)
endif()

# colon3r_fuzz_replay(BINARY PREFIX TARGET...): the replay binary of these targets and its tests.
function(colon3r_fuzz_replay binary prefix)
  if(NOT ARGN)
    return()
  endif()
  add_executable(${binary} fuzz_replay.cpp fuzz_support.cpp)
  foreach(t ${ARGN})
    target_sources(${binary} PRIVATE ${t}_fuzz.cpp)
    target_link_libraries(${binary} PRIVATE ${_fuzz_deps_${t}})
  endforeach()
  target_link_libraries(${binary} PRIVATE colon3r::flags ${_fuzz_deps})
  target_include_directories(${binary} PRIVATE ${_fuzz_includes})
  target_compile_definitions(${binary} PRIVATE COLON3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  set_target_properties(${binary} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_test(NAME ${prefix}.seeds COMMAND ${binary} --check-seeds)
  set_tests_properties(${prefix}.seeds PROPERTIES ENVIRONMENT "COLON3R_LOG_LEVEL=warn")
  foreach(t ${ARGN})
    set(_dir ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
    if(IS_DIRECTORY ${_dir})
      add_test(NAME ${prefix}.${t}.corpus COMMAND ${binary} ${t} --expect-refused ${_dir})
    endif()
  endforeach()
endfunction()
colon3r_fuzz_replay(fuzz_replay fuzz ${_fuzz_targets})
colon3r_fuzz_replay(fuzz_replay_stack fuzz_stack ${_fuzz_stack_targets})

if(COLON3R_FUZZ)
  foreach(t ${_fuzz_targets} ${_fuzz_stack_targets})
    add_executable(fuzz_${t} ${t}_fuzz.cpp fuzz_support.cpp)
    target_link_libraries(fuzz_${t} PRIVATE colon3r::flags ${_fuzz_deps} ${_fuzz_deps_${t}})
    target_include_directories(fuzz_${t} PRIVATE ${_fuzz_includes})
    target_compile_definitions(fuzz_${t} PRIVATE COLON3R_LIBFUZZER=1
                                                 COLON3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    set_target_properties(fuzz_${t} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
  endforeach()
endif()
