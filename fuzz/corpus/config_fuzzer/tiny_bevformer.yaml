# Tiny BEVFormer: the tiny network with temporal self-attention on the previous selected BEV.
_base_: cvtocc.yaml
data:
  temporal:
    policy: large_interval
    zero_bev_when_empty: false  # Waymo TSA: no zero BEV at scene start (spec §2.3)
model:
  fusion:
    kind: temporal_self_attention
