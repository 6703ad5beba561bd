# BEVFormer baseline on Occ3D-Waymo (bevformer_waymo): temporal self-attention on the previous BEV (t - 5),
# not aligned by ego motion, as the authors' code does (set model.fusion.align_previous_bev for the aligned
# variant). No refine loss (TSA returns no refine logits).
_base_: cvtocc_waymo.yaml
data:
  temporal:
    policy: large_interval
    zero_bev_when_empty: false  # Waymo TSA: no zero BEV at scene start (spec §2.3)
model:
  fusion:
    kind: temporal_self_attention
