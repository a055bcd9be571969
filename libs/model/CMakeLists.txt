# colon3r::model — VGGT (aggregator, camera head, depth / point DPT heads) as torch::nn modules
# with the official state-dict names, configs, strict checkpoint loading and saving, LoRA,
# the trained / frozen parameter groups and self-describing checkpoints (manifest).
colon3r_add_library(model
  SOURCES src/vggt_config.cpp src/layers.cpp src/aggregator.cpp src/camera_head.cpp
          src/dpt_head.cpp src/vggt.cpp src/checkpoint.cpp src/lora.cpp
          src/parameter_groups.cpp src/checkpoint_manifest.cpp src/vggt_graph.cpp
          src/vggt_training_graph.cpp
  PUBLIC_DEPS colon3r::core colon3r::tensor colon3r::geometry colon3r::idl_proto
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
# Written into checkpoint manifests (one file, so that a version bump recompiles only it).
set_source_files_properties(src/checkpoint_manifest.cpp PROPERTIES
  COMPILE_DEFINITIONS COLON3R_VERSION_STRING="${PROJECT_VERSION}")
# The fused q/k LayerNorm + RoPE kernel of the attention blocks, the DPT heads' NHWC bilinear
# resize and convolution epilogue (inference on CUDA).
# Its own object library, so that nvcc sees none of LibTorch's interface flags.
if(COLON3R_WITH_CUDA)
  add_library(colon3r_model_cuda OBJECT src/qk_norm_rope.cu src/upsample_nhwc.cu
                                         src/nhwc_epilogue.cu)
  target_sources(colon3r_model PRIVATE $<TARGET_OBJECTS:colon3r_model_cuda>)
endif()
