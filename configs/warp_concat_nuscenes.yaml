# WarpConcat baseline on Occ3D-nuScenes (not an official config; the Waymo baseline on the nuScenes network).
_base_: cvtocc_nuscenes.yaml
model:
  fusion:
    kind: warp_concat
