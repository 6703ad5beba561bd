# Custom operators with a direct kernel and a plain reference beside it.
cvtocc_add_layer(ops
  SOURCES ms_deform_attn.cpp modulated_deform_conv.cpp cost_volume_sampling.cpp conv3d_depth_slices.cpp
  DEPENDS cvtocc::geometry)
