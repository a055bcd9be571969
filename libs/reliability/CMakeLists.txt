# colon3r::reliability — the hierarchical quasi-rigid reliability w = w_seq * w_pair * w_pix of
# METHOD.md §5 (Eqs. 8-11), computed from teacher and student predictions, without gradient.
colon3r_add_library(reliability
  SOURCES src/options.cpp src/reliability.cpp src/pixel_terms.cpp src/image_quality.cpp
          src/tensor_checks.cpp
  PUBLIC_DEPS colon3r::geometry colon3r::core)
