# Tiny CVT-Occ: the tiny network with the cost-volume module over 4 frames 0.2 s apart.
_base_: bevformer_wotsa.yaml
data:
  temporal:
    queue_length: 7
    policy: random_interval
    interval: 2
    sampled_frames: 4
    test_offsets: [6, 4, 2, 0]
model:
  fusion:
    kind: cost_volume
    slots: 4
    temporal_net_plan: [8, 16, 16, 8]
