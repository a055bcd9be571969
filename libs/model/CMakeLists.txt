# colon3r::model — VGGT (aggregator, camera head, depth / point DPT heads) as torch::nn modules
# with the official state-dict names, configs, strict checkpoint loading and saving.
colon3r_add_library(model
  SOURCES src/vggt_config.cpp src/layers.cpp src/aggregator.cpp src/camera_head.cpp
          src/dpt_head.cpp src/pose_encoding.cpp src/vggt.cpp src/checkpoint.cpp
  PUBLIC_DEPS colon3r::core colon3r::tensor
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
