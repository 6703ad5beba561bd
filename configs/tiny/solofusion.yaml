# Tiny SOLOFusion: the tiny backbone (ResNet-18, from scratch), grid, data and recipe of the other tiny configs,
# with SOLOFusion's own BEV path shrunk alike: 28 depth bins of 2 m, 16-wide BEV, stereo at 1/4 with 16
# channels in 4 groups against t - 5, the 30-frame history fused at t - 5 ... t - 30, a two-stage BEV encoder
# (the 50 x 50 BEV halves once) to 64 channels, and the tiny decoder as its head. Trained by streaming, one
# stream of scenes (the paper-scale and experiment configs take the authors' eight). SOLOFusion's own network:
# it inherits no key of the BEVFormer family.
_base_: [../solofusion_waymo.yaml, common.yaml]
data:
  temporal:
    streams: 1
model:
  solofusion:
    neck_channels: [16, 16, 16, 16]
    view_transformer:
      depth_bins: [2.0, 58.0, 2.0]
      channels: 16
      depth_channels: 32
      depth_blocks: 1
    stereo:
      channels: 16
      groups: 4
    stereo_neck_channels: [16, 16, 16, 16]   # the paper's 4 x 64 -> final_conv -> 64, scaled to 16
    pre_process_blocks: 1
    fused_channels: 32
    bev_encoder_blocks: [1, 1]
    bev_encoder_channels: [32, 64]
    bev_encoder_strides: [1, 2]
    bev_encoder_output_ids: [0, 1]   # stage 0 is at the BEV's resolution already (the paper's: [-1, 0, 1, 2])
    bev_neck_channels: [32, 32]
