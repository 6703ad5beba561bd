# Experiment-family SOLOFusion: the image-space cost volume (short-term stereo against t - 5, 0.5 s) and the
# long-term fusion of the BEVs at t - 5 ... t - 30 (the same 3 s span as CVT-Occ's 7 frames 0.5 s apart),
# trained by streaming under the recipe and budget of experiment/bevformer_wotsa.yaml; the network is
# tiny/solofusion.yaml's.
_base_: bevformer_wotsa.yaml
data:
  temporal:
    queue_length: 1
    policy: streaming
    # Eight streams of scenes, each its own history, as the authors train (one stream per GPU, 8 GPUs), in the
    # form that keeps the grid's budget: one frame per step, the streams taken in turn (issue 35).
    streams: 8
    sampled_frames: 1
    test_offsets: [0]
model:
  backbone:
    out_indices: [0, 1, 2, 3]
  fusion:
    kind: solofusion
    slots: 1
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
