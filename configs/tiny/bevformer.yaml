# Tiny BEVFormer: the tiny network with temporal self-attention on the previous selected BEV.
_base_: cvtocc.yaml
data:
  temporal:
    policy: large_interval
model:
  fusion:
    kind: temporal_self_attention
