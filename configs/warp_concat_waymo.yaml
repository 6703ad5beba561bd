# WarpConcat baseline on Occ3D-Waymo (bevformer_wrapconcat_waymo): history volumes warped to the current frame,
# concatenated and fused by a bottleneck residual block.
_base_: cvtocc_waymo.yaml
data:
  temporal:
    policy: large_interval
model:
  fusion:
    kind: warp_concat
