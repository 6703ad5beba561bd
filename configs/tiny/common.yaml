# The tiny family's shared parts: the synthetic `tiny` preset's grid (a 50 x 50 x 8 grid of 1.6 x 1.6 x 0.8 m voxels)
# and images (96 x 160, rendered at their final size), ResNet-18 trained from scratch (no frozen stages, BatchNorm
# trained, DCN in layer4), the decoder, and the small-scale recipe. Every tiny network's config takes it as its
# last base (tiny/bevformer_wotsa.yaml for the BEVFormer family, tiny/solofusion.yaml for SOLOFusion).
grid:
  point_cloud_range: [-40.0, -40.0, -1.0, 40.0, 40.0, 5.4]
  voxel_size: [1.6, 1.6, 0.8]
data:
  images:
    scale: 1.0
  loader:
    workers: 1
    prefetch: 2
model:
  input_size: [96, 160]
  backbone:
    depth: 18
    style: pytorch
    frozen_stages: -1
    dcn_stages: [0, 0, 0, 1]
    norm_eval: false
    norm_requires_grad: true
  decoder:
    conv_num: 1
    aspp_dilations: [1, 2]
    pillar_h: 2
    predicter_hidden: 32
# The small-scale recipe (docs/results.md §1): 6 epochs of 160 steps (960), each epoch the first 160 frames of a
# fresh shuffle of the tiny preset's 960 train frames (the first demos trained 6 full epochs of 160 frames), a
# higher LR with a short warmup, the cosine stepped per iteration (the paper steps it per epoch over 8 epochs),
# and CE-OHEM class weights fitted to the train split's class frequencies with a soft exponent, (n_free / n_c)^0.15
# (with the official Waymo weights, 3.5-22 against free's 1, the from-scratch model called most free space occupied).
loss:
  class_weight_power: 0.15
train:
  epochs: 6
  epoch_length: 160
  optimizer:
    lr: 2.0e-3
  schedule:
    by: iteration
    warmup_iters: 20
