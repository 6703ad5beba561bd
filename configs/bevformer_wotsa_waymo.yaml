# Single-frame BEVFormer without temporal self-attention on Occ3D-Waymo (bevformer_wotsa_waymo): the network
# of the paper with no temporal fusion.
data:
  temporal:
    queue_length: 1
    policy: normal
    sampled_frames: 1
    test_offsets: [0]
model:
  fusion:
    kind: none
    slots: 1
