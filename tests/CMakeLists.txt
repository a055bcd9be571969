# One gtest binary per library (tests/<lib>/*_test.cpp), plus CLI tests that run the real binary.
file(GLOB _core_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core/*_test.cpp)
colon3r_add_test(core SOURCES ${_core_tests} DEPS colon3r::core nlohmann_json::nlohmann_json)

file(GLOB _tensor_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tensor/*_test.cpp)
colon3r_add_test(tensor SOURCES ${_tensor_tests} DEPS colon3r::tensor)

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

file(GLOB _pipeline_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/pipeline/*_test.cpp)
if(_pipeline_tests AND TARGET colon3r::pipeline)
  colon3r_add_test(pipeline SOURCES ${_pipeline_tests} DEPS colon3r::pipeline)
endif()

# CLI tests spawn the real `colon3r` binary; they find it through COLON3R_CLI.
file(GLOB _cli_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integration/*_test.cpp)
if(NOT TARGET colon3r::pipeline)  # these drive data / pipeline commands
  list(FILTER _cli_tests EXCLUDE REGEX "cli_(data|eval|train)[a-z_]*_test\\.cpp$")
endif()
if(_cli_tests)
  colon3r_add_test(integration SOURCES ${_cli_tests} DEPS colon3r::metrics colon3r::tensor
    nlohmann_json::nlohmann_json)
  target_compile_definitions(integration_test PRIVATE COLON3R_CLI="$<TARGET_FILE:colon3r>")
  add_dependencies(integration_test colon3r)
endif()
