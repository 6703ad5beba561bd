# Custom operators with a direct kernel and a plain reference beside it, dispatched by device (op_dispatch.h).
cvtocc_add_layer(ops
  SOURCES op_dispatch.cpp ms_deform_attn.cpp modulated_deform_conv.cpp cost_volume_sampling.cpp conv3d_depth_slices.cpp
          cost_volume_conv.cpp voxel_pooling.cpp stereo_correlation.cpp
  DEPENDS cvtocc::geometry)
