# The demo's model measured: `make demo`'s config (configs/tiny/cvtocc.yaml: tiny CVT-Occ, 960 steps) on the
# demo's data (`synth --preset tiny`: 32 scenes of 40 frames, the last 8 val), three seeds, beside the tiny
# single-frame model of the same recipe and budget. Seed 0 is the demo itself (the CLI's default seed).
#   ./build/cvtocc experiment run experiments/demo.yaml
#   ./build/cvtocc experiment report experiments/demo.yaml --tier full --update docs/results.md
name: demo
title: The demo's tiny models on the demo's data
dataset: {preset: tiny, seed: 0}
tiers:
  full:
    seeds: [0, 1, 2]

cells:
  wotsa:  {label: tiny BEVFormer w/o TSA, config: ../configs/tiny/bevformer_wotsa.yaml,
           attrs: {frames: "1", history: none}}
  cvtocc: {label: tiny CVT-Occ (the demo), config: ../configs/tiny/cvtocc.yaml,
           attrs: {frames: "4", history: frames}}

tables:
  classes:
    title: "The demo's data: tiny CVT-Occ against the tiny single-frame model"
    kind: classes
    cells: [wotsa, cvtocc]
  splits:
    title: "The demo's data: binary occupancy, range and ego speed"
    kind: splits
    cells: [wotsa, cvtocc]
  volume:
    title: "The demo's data: how much each model predicts occupied"
    kind: volume
    cells: [wotsa, cvtocc]

claims:
  - {text: tiny CVT-Occ beats the tiny single-frame model, table: classes, terms: [[1, cvtocc, miou], [-1, wotsa, miou]]}
  # Added with RayIoU (issue 17), before the grid's runs were evaluated again to measure it.
  - {text: tiny CVT-Occ beats the tiny single-frame model in RayIoU, table: classes, terms: [[1, cvtocc, rayiou], [-1, wotsa, rayiou]]}
