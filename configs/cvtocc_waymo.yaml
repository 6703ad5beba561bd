# CVT-Occ on Occ3D-Waymo at paper scale (the official cvtocc_waymo config): ResNet-101-DCN, FPN, 4 encoder
# layers, the cost-volume temporal module over 7 frames 0.5 s apart, the conv decoder, CE-OHEM + refine loss.
# Every value not set here is the typed default (`cvtocc config` prints them all).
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
