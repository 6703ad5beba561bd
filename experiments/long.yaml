# A longer budget on the experiment world (docs/results.md §4, issue 33): the four cells of the parallax grid at
# four times the paper grid's steps (2,040: 12 epochs of 170 frames; only the schedule changes, the cosine spans
# all of them), each run also evaluated from its checkpoints after 510 and 1,020 steps (epochs 3 and 6), so that
# each method has a learning curve with spread; the history ablations on the final weights.
#   ./build/cvtocc experiment run experiments/long.yaml
#   ./build/cvtocc experiment report experiments/long.yaml --tier full --update docs/results.md --charts docs/results
# The design and the claims below were written down on 2026-12-23 before any run of this grid. The 510-step
# records of experiments/paper.yaml stay as they are.
name: long
title: The experiment world at 2,040 steps
dataset: {preset: experiment, seed: 0}
tiers:
  full:
    seeds: [0, 1, 2]
    set: [train.epochs=12]
    checkpoint_epochs: [3, 6]
  quick:
    # A check that the grid runs: one seed, three short epochs on a smaller world, a curve from epochs 1 and 2.
    seeds: [0]
    set: [train.epochs=3, train.epoch_length=20, train.schedule.warmup_iters=5]
    checkpoint_epochs: [1, 2]
    dataset: {scenes: 8, frames: 40, val_scenes: 4}

cells:
  wotsa:         {label: BEVFormer w/o TSA, config: ../configs/experiment/bevformer_wotsa.yaml,
                  attrs: {frames: "1", history: none}}
  bevformer:     {label: BEVFormer, config: ../configs/experiment/bevformer.yaml,
                  attrs: {frames: "7", history: frames}}
  cvtocc:        {label: CVT-Occ, config: ../configs/experiment/cvtocc.yaml,
                  attrs: {frames: "7", history: frames}}
  cvtocc_copies: {label: CVT-Occ with copies of the current frame (zero parallax),
                  config: ../configs/experiment/cvtocc.yaml, set: [model.fusion.history_source=current_copies],
                  attrs: {frames: "7", history: "copies of the current frame"}}

tables:
  classes:
    title: "2,040 steps: temporal fusion methods (7 frames, 0.5 s apart)"
    kind: classes
    cells: [wotsa, bevformer, cvtocc, cvtocc_copies]
  curve:
    title: "2,040 steps: mIoU and Non-Free IoU against training steps (the same runs' checkpoints)"
    kind: learning_curve
    columns: [miou, occupied_iou]
    cells: [wotsa, bevformer, cvtocc, cvtocc_copies]
    note: >-
      The points at 510 and 1,020 steps are the checkpoints of the 2,040-step runs, taken while their cosine
      schedule is still high: they are not the 510-step runs of the paper grid, whose schedule ends there.
  splits:
    title: "2,040 steps: binary occupancy, range and ego speed"
    kind: splits
    cells: [wotsa, bevformer, cvtocc, cvtocc_copies]
  reliance:
    title: "2,040 steps: history reliance (the final weights, the history ablated at test time)"
    kind: reliance
    cells: [bevformer, cvtocc, cvtocc_copies]
  volume:
    title: "2,040 steps: how much each method predicts occupied"
    kind: volume
    cells: [wotsa, bevformer, cvtocc, cvtocc_copies]

claims:
  # Registered 2026-12-23, before the runs (issue 33).
  - {text: CVT-Occ beats its zero-parallax control, table: classes,
     terms: [[1, cvtocc, miou], [-1, cvtocc_copies, miou]]}
  - {text: CVT-Occ beats BEVFormer w/o TSA, table: classes, terms: [[1, cvtocc, miou], [-1, wotsa, miou]]}
  - {text: CVT-Occ beats BEVFormer, table: classes, terms: [[1, cvtocc, miou], [-1, bevformer, miou]]}
  - {text: BEVFormer (TSA) beats BEVFormer w/o TSA, table: classes, terms: [[1, bevformer, miou], [-1, wotsa, miou]]}
  - {text: "The gap between CVT-Occ and its control opens with training (2,040 against 510 steps)", table: curve,
     terms: [[1, cvtocc, miou], [-1, cvtocc_copies, miou], [-1, cvtocc, "step:510:miou"], [1, cvtocc_copies, "step:510:miou"]]}
  - {text: "A longer budget helps CVT-Occ: 2,040 steps beat the paper grid's 510-step runs", table: classes,
     terms: [[1, cvtocc, miou], [-1, cvtocc, miou, paper.yaml]]}
  - {text: "CVT-Occ relies on its history's parallax: mIoU falls with copies of the current frame", table: reliance,
     terms: [[1, cvtocc, "reliance:copies:miou"]]}
  - {text: "CVT-Occ relies on its history's content: mIoU falls with a shuffled history", table: reliance,
     terms: [[1, cvtocc, "reliance:shuffled:miou"]]}
