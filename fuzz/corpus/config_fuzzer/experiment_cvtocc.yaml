# Experiment-family CVT-Occ: the cost volume over 7 frames 0.5 s apart (the paper's default, Table 2 (e)).
_base_: bevformer_wotsa.yaml
data:
  temporal:
    queue_length: 31
    policy: random_interval
    interval: 5
    sampled_frames: 7
    test_offsets: [30, 25, 20, 15, 10, 5, 0]
model:
  fusion:
    kind: cost_volume
    slots: 7
    temporal_net_plan: [8, 16, 16, 8]
