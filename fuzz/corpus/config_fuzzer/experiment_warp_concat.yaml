# Experiment-family BEVFormer-WarpConcat: the history volumes warped to the current frame and concatenated,
# the same 7-frame, 0.5 s queue as CVT-Occ.
_base_: cvtocc.yaml
data:
  temporal:
    policy: large_interval
model:
  fusion:
    kind: warp_concat
