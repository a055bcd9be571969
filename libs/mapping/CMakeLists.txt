# colon3r::mapping — one map from many windows: robust Sim(3) chaining of overlapping windows, the
# global trajectory, confidence-weighted voxel fusion with a bounded footprint, the surface (TSDF
# where Open3D is present), the files people open (PLY, glTF, TUM trajectory, PNG, map.json) and
# map quality against ground truth (ATE, chamfer, coverage). Every src/*.cpp joins the library.
file(GLOB _mapping_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
colon3r_add_library(mapping
  SOURCES ${_mapping_sources}
  PUBLIC_DEPS colon3r::geometry colon3r::data colon3r::core colon3r::idl_proto
  PRIVATE_DEPS colon3r::tensor nlohmann_json::nlohmann_json)
