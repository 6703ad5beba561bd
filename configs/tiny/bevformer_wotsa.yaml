# The tiny family: the paper's network shrunk to train in minutes on two CPU cores, on the synthetic `tiny`
# preset (tiny/common.yaml: its grid, images, backbone, decoder and recipe). The BEVFormer family's parts: a
# 64-wide BEV (8 channels x 8 height voxels), 2 encoder layers. This file is the single-frame model; the others
# add temporal fusion.
_base_: [../bevformer_wotsa_waymo.yaml, common.yaml]
model:
  neck:
    out_channels: 64
  encoder:
    embed_dims: 64
    num_layers: 2
    num_heads: 4
    ffn_channels: 128
    dropout: 0.0
  positional_height_rows: 8
