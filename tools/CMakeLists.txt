# The `colon3r` command line: one binary, one file per subcommand, a table in commands.cpp.
add_executable(colon3r
  colon3r/main.cpp colon3r/commands.cpp colon3r/cmd_info.cpp colon3r/cmd_metrics.cpp
  colon3r/cmd_example_window.cpp colon3r/cmd_predict.cpp colon3r/cmd_vggt_loss.cpp colon3r/cmd_bench_predict.cpp)
target_include_directories(colon3r PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/colon3r)
target_link_libraries(colon3r PRIVATE colon3r::flags colon3r::core colon3r::tensor colon3r::metrics
  colon3r::model colon3r::training nlohmann_json::nlohmann_json)
target_compile_definitions(colon3r PRIVATE COLON3R_HAVE_METRICS)
if(TARGET colon3r::data)
  target_sources(colon3r PRIVATE colon3r/cmd_simulate.cpp colon3r/cmd_inspect.cpp)
  target_link_libraries(colon3r PRIVATE colon3r::data nlohmann_json::nlohmann_json)
  target_compile_definitions(colon3r PRIVATE COLON3R_HAVE_DATA)
endif()
if(TARGET colon3r::pipeline)
  target_link_libraries(colon3r PRIVATE colon3r::pipeline)
  target_compile_definitions(colon3r PRIVATE COLON3R_HAVE_PIPELINE)
  target_sources(colon3r PRIVATE colon3r/cmd_train.cpp colon3r/cmd_compare.cpp
    colon3r/cmd_bench_update.cpp)
endif()
if(TARGET colon3r::report)
  target_link_libraries(colon3r PRIVATE colon3r::report)
  target_compile_definitions(colon3r PRIVATE COLON3R_HAVE_REPORT)
  target_sources(colon3r PRIVATE colon3r/cmd_eval.cpp colon3r/cmd_reliability.cpp
    colon3r/cmd_study.cpp)
endif()
if(TARGET colon3r::mapping AND TARGET colon3r::pipeline)
  # `colon3r reconstruct` (a dataset -> map directory) and `colon3r eval-map` (map quality).
  target_link_libraries(colon3r PRIVATE colon3r::mapping)
  target_compile_definitions(colon3r PRIVATE COLON3R_HAVE_MAPPING)
  foreach(_cmd cmd_reconstruct cmd_eval_map)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/colon3r/${_cmd}.cpp)
      target_sources(colon3r PRIVATE colon3r/${_cmd}.cpp)
    endif()
  endforeach()
endif()
if(TARGET colon3r::service_runtime)
  target_link_libraries(colon3r PRIVATE colon3r::service_runtime)
  target_compile_definitions(colon3r PRIVATE COLON3R_HAVE_SERVICES)
  target_sources(colon3r PRIVATE colon3r/cmd_launch.cpp)
  # `colon3r launch` starts the services built beside it.
  add_dependencies(colon3r colon3r-ingest colon3r-teacher colon3r-reliability colon3r-student
                   colon3r-gate)
  if(TARGET colon3r-mapper)
    add_dependencies(colon3r colon3r-mapper)
  endif()
endif()
set_target_properties(colon3r PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
add_subdirectory(bench)
