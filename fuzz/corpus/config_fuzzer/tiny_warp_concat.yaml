# Tiny WarpConcat: the tiny network with the warp-and-concatenate baseline.
_base_: cvtocc.yaml
data:
  temporal:
    policy: large_interval
model:
  fusion:
    kind: warp_concat
