# colon3r::report — what a person looks at: the evaluation report (HTML page, PNG depth strips and
# point-cloud snapshots, PLY point cloud) and the reliability inspection report (term grids, pair
# and frame pictures, summary.json, HTML). Depends on colon3r::pipeline for the evaluation results;
# nothing below it depends on it. Every src/*.cpp joins the library.
file(GLOB _report_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
colon3r_add_library(report
  SOURCES ${_report_sources}
  PUBLIC_DEPS colon3r::pipeline colon3r::reliability colon3r::data colon3r::metrics colon3r::core
  PRIVATE_DEPS colon3r::mapping ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
