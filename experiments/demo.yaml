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
  # An option measured on its own (issue 34), added 2026-12-24 before any run of it: the demo's model trained with
  # train.precision bfloat16 (products and convolutions under autocast, float32 islands; docs/performance.md §6).
  cvtocc_bf16: {label: tiny CVT-Occ trained in bfloat16, config: ../configs/tiny/cvtocc.yaml,
                set: [train.precision=bfloat16],
                attrs: {frames: "4", history: frames}}
  # The option on SOLOFusion (issue 34's third sitting), added 2026-12-24 before any run of either cell: tiny
  # SOLOFusion (configs/tiny/solofusion.yaml, the same data, recipe and budget) in float32 and in bfloat16.
  solofusion: {label: tiny SOLOFusion, config: ../configs/tiny/solofusion.yaml,
               attrs: {frames: "7", history: "streamed, 1 stream"}}
  solofusion_bf16: {label: tiny SOLOFusion trained in bfloat16, config: ../configs/tiny/solofusion.yaml,
                    set: [train.precision=bfloat16],
                    attrs: {frames: "7", history: "streamed, 1 stream"}}

tables:
  classes:
    title: "The demo's data: tiny CVT-Occ against the tiny single-frame model"
    kind: classes
    cells: [wotsa, cvtocc, cvtocc_bf16]
  splits:
    title: "The demo's data: binary occupancy, range and ego speed"
    kind: splits
    cells: [wotsa, cvtocc, cvtocc_bf16]
  volume:
    title: "The demo's data: how much each model predicts occupied"
    kind: volume
    cells: [wotsa, cvtocc, cvtocc_bf16]
  solofusion_precision:
    title: "The demo's data: tiny SOLOFusion trained in float32 and in bfloat16"
    kind: classes
    cells: [solofusion, solofusion_bf16]

claims:
  - {text: tiny CVT-Occ beats the tiny single-frame model, table: classes, terms: [[1, cvtocc, miou], [-1, wotsa, miou]]}
  # Added with RayIoU (issue 17), before the grid's runs were evaluated again to measure it.
  - {text: tiny CVT-Occ beats the tiny single-frame model in RayIoU, table: classes, terms: [[1, cvtocc, rayiou], [-1, wotsa, rayiou]]}
  # Registered with the bfloat16 cell (issue 34, 2026-12-24), before its runs: what the option would cost.
  - {text: "(option) tiny CVT-Occ trained in float32 beats the same trained in bfloat16", table: classes,
     terms: [[1, cvtocc, miou], [-1, cvtocc_bf16, miou]]}
  # Registered with the SOLOFusion cells (2026-12-24), before their runs: what the option costs SOLOFusion.
  - {text: "(option) tiny SOLOFusion trained in float32 beats the same trained in bfloat16", table: solofusion_precision,
     terms: [[1, solofusion, miou], [-1, solofusion_bf16, miou]]}
