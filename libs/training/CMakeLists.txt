# colon3r::training — VGGT's training objective (VGGT.md §11): camera, depth and point losses and
# the ground-truth normalisation the trainer applies before them, on at::Tensor with autograd;
# and the building blocks of stage-2 adaptation (METHOD.md §3-§4): LR and lambda_t schedules,
# the teacher gate, the EMA / sync of the teacher, and the target losses L_cv, L_anc and the
# scale drift. (colon3r::model must not depend on this library.)
colon3r_add_library(training
  SOURCES src/vggt_losses.cpp src/vggt_normalization.cpp
          src/tensor_shape.cpp
          src/schedules.cpp src/gate.cpp src/ema.cpp src/target_losses.cpp
          src/adamw.cpp
  PUBLIC_DEPS colon3r::core colon3r::tensor colon3r::geometry colon3r::model
  PRIVATE_DEPS colon3r::idl_proto)
