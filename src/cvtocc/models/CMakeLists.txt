# The network (spec §3). Knows nothing of files, datasets or training.
cvtocc_add_layer(models
  SOURCES conv_module.cpp fusion/temporal_net.cpp fusion/cost_volume.cpp fusion/warp_concat.cpp
  DEPENDS cvtocc::ops)
