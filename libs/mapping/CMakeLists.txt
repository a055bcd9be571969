# colon3r::mapping — one map from many windows: robust Sim(3) chaining of overlapping windows, the
# global trajectory, confidence-weighted voxel fusion with a bounded footprint, the surface (TSDF
# where Open3D is present), the files people open (PLY, glTF, TUM trajectory, PNG, map.json) and
# map quality against ground truth (ATE, chamfer, coverage). Every src/*.cpp joins the library.
file(GLOB _mapping_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
colon3r_add_library(mapping
  SOURCES ${_mapping_sources}
  PUBLIC_DEPS colon3r::model colon3r::geometry colon3r::data colon3r::core colon3r::idl_proto
  PRIVATE_DEPS colon3r::tensor nlohmann_json::nlohmann_json nanoflann::nanoflann)
# The PNG rendering of the map draws with OpenCV imgproc (a public dependency of colon3r::data).
# Open3D (surface_open3d.cpp only: its headers are heavy) and tinygltf (map.glb) when found.
target_compile_definitions(colon3r_mapping PRIVATE
  COLON3R_HAVE_OPEN3D=$<BOOL:${COLON3R_HAVE_OPEN3D}>
  COLON3R_HAVE_TINYGLTF=$<BOOL:${COLON3R_HAVE_TINYGLTF}>)
if(COLON3R_HAVE_OPEN3D)
  target_link_libraries(colon3r_mapping PRIVATE Open3D::Open3D)
endif()
if(COLON3R_HAVE_TINYGLTF)
  target_link_libraries(colon3r_mapping PRIVATE TinyGLTF::TinyGLTF)
endif()
