# The three helpers every target of the tree is declared with, plus the one INTERFACE target
# that carries warnings and hardening flags.

add_library(colon3r_flags INTERFACE)
add_library(colon3r::flags ALIAS colon3r_flags)
target_compile_options(colon3r_flags INTERFACE
  $<$<COMPILE_LANGUAGE:CXX>:-Wall -Wextra -Wno-unused-parameter -fstack-protector-strong>
  $<$<AND:$<COMPILE_LANGUAGE:CXX>,$<BOOL:${COLON3R_WERROR}>>:-Werror>)
target_compile_definitions(colon3r_flags INTERFACE
  $<$<NOT:$<CONFIG:Debug>>:_FORTIFY_SOURCE=2>
  $<$<BOOL:${COLON3R_WITH_CUDA}>:COLON3R_WITH_CUDA=1>)
target_link_options(colon3r_flags INTERFACE -Wl,-z,relro,-z,now)

# colon3r_add_library(<name> SOURCES ... [PUBLIC_DEPS ...] [PRIVATE_DEPS ...])
# Defines target colon3r_<name> (alias colon3r::<name>) with include/ public.
function(colon3r_add_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(colon3r_${name} STATIC ${ARG_SOURCES})
  add_library(colon3r::${name} ALIAS colon3r_${name})
  target_include_directories(colon3r_${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(colon3r_${name} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE colon3r::flags ${ARG_PRIVATE_DEPS})
endfunction()

# colon3r_add_service(<name> SOURCES ... DEPS ...): one executable per process, colon3r-<name>.
function(colon3r_add_service name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(colon3r-${name} ${ARG_SOURCES})
  target_link_libraries(colon3r-${name} PRIVATE colon3r::flags ${ARG_DEPS})
  set_target_properties(colon3r-${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endfunction()

# colon3r_add_test(<lib> SOURCES ... DEPS ...): one gtest binary per library (<lib>_test), each
# TEST registered with ctest. Tests read their reference data from tests/fixtures/ through
# COLON3R_SOURCE_DIR (COLON3R_FIXTURES_DIR overrides it).
function(colon3r_add_test lib)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  set(target ${lib}_test)
  add_executable(${target} ${ARG_SOURCES})
  target_link_libraries(${target} PRIVATE colon3r::flags colon3r::testing ${ARG_DEPS} GTest::gmock GTest::gtest_main)
  target_compile_definitions(${target} PRIVATE
    COLON3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    COLON3R_BINARY_DIR="${CMAKE_BINARY_DIR}")
  set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  # DISCOVERY_TIMEOUT: listing the tests starts LibTorch and Cyclone DDS, which under the
  # sanitizers on a loaded 2-core machine takes longer than CMake's default 5 s.
  gtest_discover_tests(${target} DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 120 TEST_PREFIX "${lib}."
    PROPERTIES ENVIRONMENT "COLON3R_LOG_LEVEL=warn")
endfunction()
