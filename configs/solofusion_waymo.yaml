# SOLOFusion on Occ3D-Waymo at paper scale (the official solofusion_waymo config, spec §3.12): the image-space
# cost-volume family of the paper's Table 1. ResNet-101-DCN with all four stages, SECONDFPN to 512 channels at
# 1/16, the LSS view transformer (112 depth bins over [2, 58) m, 80 channels, a 200 x 200 BEV) with short-term
# stereo against t - 5 (7 hypotheses, 8 groups), long-term fusion of the BEVs at t - 5 ... t - 30, the
# ResNetForBEVDet + SECONDFPN BEV encoder (256 channels) and the z-major SOLO occupancy head; depth supervision
# removed, the same CE-OHEM. Trained by streaming: one frame per step, whole scenes in order, the history in the
# network's state. The SOLOFusion defaults (`cvtocc config --config configs/solofusion_waymo.yaml`) are the paper's,
# apart from the two keys below, whose defaults keep cvtocc's first build so that older configs mean what they meant.
data:
  temporal:
    queue_length: 1
    policy: streaming
    # The authors' eight streams (one per GPU). One frame per step takes them in turn; train.samples_per_step=8
    # takes one frame of each at once, the authors' step of 8 GPUs x 1.
    streams: 8
    sampled_frames: 1
    test_offsets: [0]
model:
  type: solofusion   # SOLOFusion's own network: the BEVFormer family's neck, encoder and fusion keys do not exist here
  backbone:
    out_indices: [0, 1, 2, 3]
  decoder:
    predicter_hidden: 32   # pts_bbox_head.predicter.0: [32, 64]
  solofusion:
    # The authors' stereo neck: 4 x 64 deblocks at 1/4, then final_conv (3x3 256 -> 128, BN, ReLU, 1x1 -> 64).
    stereo_neck_channels: [64, 64, 64, 64]
    # The authors' BEV neck (backbone_output_ids [-1, 0, 1, 2]): the fused BEV itself beside the encoder's three
    # stages, 160, 160, 320, 640 channels at strides 1, 2, 4, 8, 64 each back at 200 x 200: the head's 256.
    bev_encoder_output_ids: [-1, 0, 1, 2]
    bev_neck_channels: [64, 64, 64, 64]
