# colon3r::training — VGGT's training objective (VGGT.md §11): camera, depth and point losses and
# the ground-truth normalisation the trainer applies before them, on at::Tensor with autograd.
colon3r_add_library(training
  SOURCES src/vggt_losses.cpp src/vggt_normalization.cpp
          src/tensor_shape.cpp
  PUBLIC_DEPS colon3r::core colon3r::tensor colon3r::geometry)
