# BEVFormer baseline on Occ3D-nuScenes (bevformer_nuscenes).
_base_: cvtocc_nuscenes.yaml
model:
  fusion:
    kind: temporal_self_attention
