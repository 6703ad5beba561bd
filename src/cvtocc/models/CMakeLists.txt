# The network (spec §3). Knows nothing of files, datasets or training.
cvtocc_add_layer(models
  SOURCES conv_module.cpp
          backbone/deform_conv.cpp backbone/resnet.cpp
          neck/fpn.cpp
          encoder/positional_encoding.cpp encoder/spatial_cross_attention.cpp
          encoder/temporal_self_attention.cpp encoder/bev_encoder.cpp
          fusion/temporal_net.cpp fusion/cost_volume.cpp fusion/warp_concat.cpp
          decoder/occupancy_decoder.cpp
          occupancy_network.cpp bev_history.cpp state_dict.cpp
  DEPENDS cvtocc::ops)
