# colon3r::geometry — camera models (pinhole, Scaramuzza), SE(3)/Sim(3), VGGT pose encoding,
# depth unprojection and the cross-view transfer of METHOD.md §4, batched on at::Tensor.
colon3r_add_library(geometry
  SOURCES src/camera_models.cpp src/scaramuzza.cpp src/se3.cpp src/pose_encoding.cpp
          src/depth.cpp src/cross_view.cpp
  PUBLIC_DEPS colon3r::core colon3r::tensor Eigen3::Eigen)
