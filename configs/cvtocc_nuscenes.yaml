# CVT-Occ on Occ3D-nuScenes at paper scale (cvtocc_nuscenes): 6 cameras, normalised images at full size,
# 6 encoder layers with 8 points, the per-cell MLP decoder, plain CE over camera-visible voxels, refine x 10.
data:
  images:
    scale: 1.0
    normalize: true
  masks:
    use_infov_mask: false
  temporal:
    queue_length: 7
    policy: normal
    sampled_frames: 7
    test_offsets: [6, 5, 4, 3, 2, 1, 0]
model:
  input_size: [928, 1600]
  num_cameras: 6
  num_classes: 18
  positional_encoding: learned2d
  encoder:
    num_layers: 6
    num_points: 8
  fusion:
    kind: cost_volume
    slots: 7
  decoder:
    kind: mlp
    mlp_hidden: 512
    mlp_out: 512
loss:
  kind: cross_entropy
  class_weights: []
  refine_weight: 10.0
