# Experiment-family BEVFormer: temporal self-attention on the previous selected BEV (t - 5 at test time), the
# same 7-frame, 0.5 s queue as CVT-Occ.
_base_: cvtocc.yaml
data:
  temporal:
    policy: large_interval
    zero_bev_when_empty: false  # Waymo TSA: no zero BEV at scene start (spec §2.3)
model:
  fusion:
    kind: temporal_self_attention
