# One gtest binary per library (tests/<lib>/*_test.cpp), plus CLI tests that run the real binary.
file(GLOB _core_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core/*_test.cpp)
colon3r_add_test(core SOURCES ${_core_tests} DEPS colon3r::core nlohmann_json::nlohmann_json)

file(GLOB _tensor_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tensor/*_test.cpp)
colon3r_add_test(tensor SOURCES ${_tensor_tests} DEPS colon3r::tensor)

# Real DDS on private loopback domains (a domain id per test, deploy/cyclonedds/loopback.xml); the
# binary re-executes itself for the tests that need a second process.
file(GLOB _transport_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/transport/*_test.cpp)
if(_transport_tests AND TARGET colon3r::transport)
  colon3r_add_test(transport SOURCES ${_transport_tests} DEPS colon3r::transport)
  # DDS Security (security_test.cpp) and its permissions: every topic of names.hpp granted.
  add_test(NAME transport.make_test_pki_grants_every_topic
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/transport/make_test_pki_topics_test.sh
            ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/test-data/dds-pki-topics)
  set_tests_properties(transport.make_test_pki_grants_every_topic PROPERTIES TIMEOUT 60)
endif()

file(GLOB _geometry_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/geometry/*_test.cpp)
if(_geometry_tests)
  colon3r_add_test(geometry SOURCES ${_geometry_tests} DEPS colon3r::geometry)
endif()

file(GLOB _reliability_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/reliability/*_test.cpp)
if(_reliability_tests AND TARGET colon3r::reliability)
  colon3r_add_test(reliability SOURCES ${_reliability_tests} DEPS colon3r::reliability)
endif()

file(GLOB _data_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/data/*_test.cpp)
if(_data_tests AND TARGET colon3r::data)
  # libtiff and zlib: the image tests build files independently of colon3r::data's encoders.
  colon3r_add_test(data SOURCES ${_data_tests} DEPS colon3r::data TIFF::TIFF ZLIB::ZLIB)
  # Tests of videoio-only formats skip without it; avi_test.cpp checks the private AVI codec.
  target_compile_definitions(data_test PRIVATE COLON3R_HAVE_VIDEOIO=$<BOOL:${COLON3R_HAVE_VIDEOIO}>)
  target_include_directories(data_test PRIVATE ${PROJECT_SOURCE_DIR}/libs/data/src)
endif()

file(GLOB _metrics_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/metrics/*_test.cpp)
if(_metrics_tests)
  colon3r_add_test(metrics SOURCES ${_metrics_tests} DEPS colon3r::metrics)
endif()

file(GLOB _training_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/training/*_test.cpp)
if(_training_tests)
  colon3r_add_test(training SOURCES ${_training_tests} DEPS colon3r::training colon3r::tensor)
endif()

file(GLOB _model_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/model/*_test.cpp)
if(_model_tests)
  colon3r_add_test(model SOURCES ${_model_tests} DEPS colon3r::model)
endif()

file(GLOB _mapping_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/mapping/*_test.cpp)
if(_mapping_tests AND TARGET colon3r::mapping)
  colon3r_add_test(mapping SOURCES ${_mapping_tests} DEPS colon3r::mapping)
  # map_write_test.cpp expects map.glb exactly when the library writes it.
  target_compile_definitions(mapping_test PRIVATE
    COLON3R_HAVE_TINYGLTF=$<BOOL:${COLON3R_HAVE_TINYGLTF}>)
endif()

file(GLOB _adaptation_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/adaptation/*_test.cpp)
if(_adaptation_tests AND TARGET colon3r::adaptation)
  colon3r_add_test(adaptation SOURCES ${_adaptation_tests} DEPS colon3r::adaptation)
endif()

file(GLOB _pipeline_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/pipeline/*_test.cpp)
if(_pipeline_tests AND TARGET colon3r::pipeline)
  colon3r_add_test(pipeline SOURCES ${_pipeline_tests} DEPS colon3r::pipeline)
endif()

file(GLOB _report_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/report/*_test.cpp)
if(_report_tests AND TARGET colon3r::report)
  colon3r_add_test(report SOURCES ${_report_tests} DEPS colon3r::report)
  # evaluation_report_test.cpp evaluates the simulator windows of tests/pipeline's fixture.
  target_include_directories(report_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/pipeline)
endif()

# services/common's pieces without DDS traffic (the Prometheus text format) and the gate's
# dashboard state, compiled from services/gate.
file(GLOB _service_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/service/*_test.cpp)
if(_service_tests AND TARGET colon3r::service_runtime)
  colon3r_add_test(service SOURCES ${_service_tests} ${PROJECT_SOURCE_DIR}/services/gate/dashboard.cpp
    DEPS colon3r::service_runtime nlohmann_json::nlohmann_json)
  target_include_directories(service_test PRIVATE ${PROJECT_SOURCE_DIR}/services/gate)
endif()

# CLI tests spawn the real `colon3r` binary; they find it through COLON3R_CLI.
file(GLOB _cli_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integration/*_test.cpp)
if(NOT TARGET colon3r::pipeline)  # these drive data / pipeline commands
  list(FILTER _cli_tests EXCLUDE REGEX "cli_(data|eval|train)[a-z_]*_test\\.cpp$")
endif()
if(NOT TARGET colon3r::mapping)  # eval-map's test builds its ground-truth maps with the library
  list(FILTER _cli_tests EXCLUDE REGEX "(cli_eval_map|live_map)_test\\.cpp$")
endif()
if(NOT TARGET colon3r::service_runtime)  # the distributed run needs the transport and services
  list(FILTER _cli_tests EXCLUDE REGEX "(services|dashboard|live_ingest|live_map)_test\\.cpp$")
endif()
if(_cli_tests)
  colon3r_add_test(integration SOURCES ${_cli_tests} DEPS colon3r::metrics colon3r::tensor
    nlohmann_json::nlohmann_json)
  if(TARGET colon3r::transport)
    target_link_libraries(integration_test PRIVATE colon3r::transport)
  endif()
  target_link_libraries(integration_test PRIVATE httplib::httplib)  # dashboard_test.cpp's client
  if(TARGET colon3r::mapping)
    target_link_libraries(integration_test PRIVATE colon3r::mapping)
  endif()
  target_compile_definitions(integration_test PRIVATE COLON3R_CLI="$<TARGET_FILE:colon3r>")
  add_dependencies(integration_test colon3r)
endif()

# The live-latency bench once, as a smoke test: a short simulated video through capture -> windows
# -> tiny VGGT -> map (the numbers belong to the bench, tools/bench/live_latency.cpp).
if(TARGET live_latency)
  set(_live_dir ${CMAKE_BINARY_DIR}/test-data/live_latency)
  add_test(NAME bench.live_latency_smoke
    COMMAND sh -c "rm -rf '${_live_dir}' && '$<TARGET_FILE:colon3r>' simulate --domain invivo --format video --frames 16 --seed 5 --size 140x112 --out '${_live_dir}/seq' >/dev/null && '$<TARGET_FILE:live_latency>' --video '${_live_dir}/seq/video.avi' --preset tiny --image-size 112 --json '${_live_dir}/latency.json' && test -s '${_live_dir}/latency.json'")
  set_tests_properties(bench.live_latency_smoke PROPERTIES TIMEOUT 300)
endif()

# Fuzz targets of the parsers (tests/fuzz): replayed here on their seeds and regression files;
# fresh mutations run under libFuzzer in the clang build of tools/fuzz.sh.
if(TARGET colon3r::data)
  add_subdirectory(fuzz)
endif()
