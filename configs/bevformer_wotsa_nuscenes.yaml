# Single-frame BEVFormer without temporal self-attention on Occ3D-nuScenes (bevformer_wotsa_nuscenes).
_base_: cvtocc_nuscenes.yaml
data:
  temporal:
    queue_length: 1
    sampled_frames: 1
    test_offsets: [0]
model:
  fusion:
    kind: none
    slots: 1
