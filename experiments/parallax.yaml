# A world where depth must come from motion (docs/results.md §4, issue 33): the `parallax` preset's floating
# objects, whose angular size and texture do not depend on their distance and which never touch the ground,
# so that one frame fixes the ray to a surface but not its distance, while the ego's drive past them gives
# parallax. The four cells keep the experiment family's configs (configs/experiment/: one recipe, 510 steps)
# unchanged; only the world differs from experiments/paper.yaml. Every temporal run is also evaluated with
# its history ablated (copies, shuffled, none) on the same weights.
#   ./build/cvtocc experiment run experiments/parallax.yaml
#   ./build/cvtocc experiment report experiments/parallax.yaml --tier full --update docs/results.md --charts docs/results
# The design, the rule and the claims below were written down on 2026-12-23 before any run of this world.
name: parallax
title: "Depth from motion: the parallax world"
dataset: {preset: parallax, seed: 0}
tiers:
  full:
    seeds: [0, 1, 2]
  quick:
    # A check that the grid runs: one seed, a short schedule and a smaller world.
    seeds: [0]
    set: [train.epochs=1, train.epoch_length=40, train.schedule.warmup_iters=10]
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
  # A diagnostic, added 2026-12-23 before any run of it: CVT-Occ trained and evaluated with each history frame's
  # ground-truth labels as its BEV (model.fusion.history_source=oracle_labels): what the fusion makes of a perfect
  # history, its cost volume and gate unchanged.
  cvtocc_oracle: {label: CVT-Occ with an oracle history (the labels), config: ../configs/experiment/cvtocc.yaml,
                  set: [model.fusion.history_source=oracle_labels],
                  attrs: {frames: "7", history: "ground-truth labels"}}

tables:
  classes:
    title: "The parallax world: temporal fusion methods (7 frames, 0.5 s apart)"
    kind: classes
    cells: [wotsa, bevformer, cvtocc, cvtocc_copies]
  splits:
    title: "The parallax world: binary occupancy, range and ego speed"
    kind: splits
    cells: [wotsa, bevformer, cvtocc, cvtocc_copies, cvtocc_oracle]
  reliance:
    title: "The parallax world: history reliance (the same weights, the history ablated at test time)"
    kind: reliance
    cells: [bevformer, cvtocc, cvtocc_copies, cvtocc_oracle]
    note: >-
      Each temporal run evaluated again on its own weights with the history replaced: copies (every slot the
      current frame's BEV and pose), shuffled (the BEVs of the next val scene at the same frame positions, with
      this scene's poses) and none (each frame its method's first-frame rule). A drop is the run's metric with
      the protocol's history minus the same metric under the ablation, mean ± sd over seeds of the per-run drops.
      The control's copies ablation is its own training input: its drop there is zero by construction.
  volume:
    title: "The parallax world: how much each method predicts occupied"
    kind: volume
    cells: [wotsa, bevformer, cvtocc, cvtocc_copies]

claims:
  # Registered 2026-12-23, before the runs (issue 33).
  - {text: CVT-Occ beats its zero-parallax control, table: classes,
     terms: [[1, cvtocc, miou], [-1, cvtocc_copies, miou]]}
  - {text: CVT-Occ beats BEVFormer w/o TSA, table: classes, terms: [[1, cvtocc, miou], [-1, wotsa, miou]]}
  - {text: "CVT-Occ's gain over BEVFormer w/o TSA is larger here than on the experiment world", table: classes,
     terms: [[1, cvtocc, miou], [-1, wotsa, miou], [-1, cvtocc, miou, paper.yaml], [1, wotsa, miou, paper.yaml]]}
  # Registered with them: the geometry the world is built to need, and the history the model should lean on.
  - {text: CVT-Occ beats its zero-parallax control on binary Non-Free IoU, table: splits,
     terms: [[1, cvtocc, occupied_iou], [-1, cvtocc_copies, occupied_iou]]}
  - {text: "CVT-Occ relies on its history's content: mIoU falls with a shuffled history", table: reliance,
     terms: [[1, cvtocc, "reliance:shuffled:miou"]]}
  - {text: "CVT-Occ relies on its history's parallax: mIoU falls with copies of the current frame", table: reliance,
     terms: [[1, cvtocc, "reliance:copies:miou"]]}
  # Registered with the oracle cell (2026-12-23, before its runs): the fusion can use a history that holds the answer.
  - {text: "(diagnostic) CVT-Occ with an oracle history beats CVT-Occ", table: splits,
     terms: [[1, cvtocc_oracle, miou], [-1, cvtocc, miou]]}
  - {text: "(diagnostic) CVT-Occ with an oracle history beats CVT-Occ on binary Non-Free IoU", table: splits,
     terms: [[1, cvtocc_oracle, occupied_iou], [-1, cvtocc, occupied_iou]]}
