# The network (spec §3). Knows nothing of files, datasets or training.
cvtocc_add_layer(models
  SOURCES conv_module.cpp
          backbone/deform_conv.cpp backbone/resnet.cpp backbone/bevdet_resnet.cpp
          neck/fpn.cpp neck/second_fpn.cpp
          view_transformer/lss_view_transformer.cpp stereo/depth_hypotheses.cpp stereo/short_term_stereo.cpp
          encoder/positional_encoding.cpp encoder/spatial_cross_attention.cpp
          encoder/temporal_self_attention.cpp encoder/bev_encoder.cpp
          fusion/temporal_net.cpp fusion/cost_volume.cpp fusion/warp_concat.cpp fusion/long_term_bev_fusion.cpp
          decoder/occupancy_decoder.cpp decoder/solo_occupancy_head.cpp
          model_config.cpp occupancy_model.cpp occupancy_network.cpp solofusion_network.cpp bev_history.cpp
          state_dict.cpp
  DEPENDS cvtocc::ops)
