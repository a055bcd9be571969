# colon3r::metrics — the evaluation protocol of METHOD.md §6: depth (AbsRel, delta_1), pointmap
# (normalised L2, p95), pose (RPE), the in-vivo cross-view residual CV, and the report table.
colon3r_add_library(metrics
  SOURCES src/depth_metrics.cpp src/pointmap_metrics.cpp src/pose_metrics.cpp
          src/cross_view_residual.cpp src/report.cpp src/study_stats.cpp
          src/tensor_checks.cpp
  PUBLIC_DEPS colon3r::geometry colon3r::tensor
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
