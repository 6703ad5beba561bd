# The paper's experiments (Tables 1-3, Fig. 4) and two controls beyond it, on the synthetic `experiment` world.
#   ./build/cvtocc experiment run experiments/paper.yaml --table table1 [--tier quick]
#   ./build/cvtocc experiment report experiments/paper.yaml --tier full --update docs/results.md --charts docs/results
# Every cell is a config of configs/experiment/ (one recipe and budget for all) plus the overrides below; a cell
# that appears in several tables is run once. Seeds change the initialisation and the data order; the world is
# the same for every run. docs/results.md explains the design, the parallax budget and the rule for claims.
name: paper
title: CVT-Occ's experiments on the synthetic world
dataset: {preset: experiment, seed: 0}
tiers:
  full:
    seeds: [0, 1, 2]
  quick:
    # The same grids with one seed, a short schedule and a smaller world: a check that everything runs.
    seeds: [0]
    set: [train.epochs=1, train.epoch_length=40, train.schedule.warmup_iters=10]
    dataset: {scenes: 8, frames: 40, val_scenes: 4}

cells:
  wotsa:       {label: BEVFormer w/o TSA, config: ../configs/experiment/bevformer_wotsa.yaml,
                attrs: {frames: "1", interval_s: "–", span_s: "0", history: none, line_of_sight: "–"}}
  bevformer:   {label: BEVFormer, config: ../configs/experiment/bevformer.yaml,
                attrs: {frames: "7", interval_s: "0.5", span_s: "3.0"}}
  warp_concat: {label: BEVFormer-WarpConcat, config: ../configs/experiment/warp_concat.yaml,
                attrs: {frames: "7", interval_s: "0.5", span_s: "3.0"}}
  solofusion:  {label: SOLOFusion, config: ../configs/experiment/solofusion.yaml,
                attrs: {frames: "7", interval_s: "0.5", span_s: "3.0", history: "streamed: stereo t - 0.5 s, BEVs to t - 3 s"}}
  cvtocc:      {label: CVT-Occ, config: ../configs/experiment/cvtocc.yaml,
                attrs: {exp: "(e)", frames: "7", interval_s: "0.5", span_s: "3.0", cvt_supervision: "yes",
                        history: frames, line_of_sight: ego origin}}
  # Table 2: frames x interval, and CVT supervision.
  cvtocc_3f_01: {label: "(a) CVT-Occ 3 x 0.1 s", config: ../configs/experiment/cvtocc.yaml,
                 set: [data.temporal.queue_length=3, data.temporal.interval=1, data.temporal.sampled_frames=3,
                       "data.temporal.test_offsets=[2, 1, 0]", model.fusion.slots=3],
                 attrs: {exp: "(a)", frames: "3", interval_s: "0.1", span_s: "0.2", cvt_supervision: "yes"}}
  cvtocc_3f_03: {label: "(b) CVT-Occ 3 x 0.3 s", config: ../configs/experiment/cvtocc.yaml,
                 set: [data.temporal.queue_length=7, data.temporal.interval=3, data.temporal.sampled_frames=3,
                       "data.temporal.test_offsets=[6, 3, 0]", model.fusion.slots=3],
                 attrs: {exp: "(b)", frames: "3", interval_s: "0.3", span_s: "0.6", cvt_supervision: "yes"}}
  cvtocc_7f_01: {label: "(c) CVT-Occ 7 x 0.1 s", config: ../configs/experiment/cvtocc.yaml,
                 set: [data.temporal.queue_length=7, data.temporal.interval=1,
                       "data.temporal.test_offsets=[6, 5, 4, 3, 2, 1, 0]"],
                 attrs: {exp: "(c)", frames: "7", interval_s: "0.1", span_s: "0.6", cvt_supervision: "yes"}}
  cvtocc_7f_03: {label: "(d) CVT-Occ 7 x 0.3 s", config: ../configs/experiment/cvtocc.yaml,
                 set: [data.temporal.queue_length=19, data.temporal.interval=3,
                       "data.temporal.test_offsets=[18, 15, 12, 9, 6, 3, 0]"],
                 attrs: {exp: "(d)", frames: "7", interval_s: "0.3", span_s: "1.8", cvt_supervision: "yes"}}
  cvtocc_no_cvt_loss: {label: "(f) CVT-Occ without CVT supervision", config: ../configs/experiment/cvtocc.yaml,
                       set: [loss.use_refine_loss=false],
                       attrs: {exp: "(f)", frames: "7", interval_s: "0.5", span_s: "3.0", cvt_supervision: "no"}}
  # Fig. 4: BEVFormer at the spans of (c) and (d).
  bevformer_7f_01: {label: BEVFormer 7 x 0.1 s, config: ../configs/experiment/bevformer.yaml,
                    set: [data.temporal.queue_length=7, data.temporal.interval=1,
                          "data.temporal.test_offsets=[6, 5, 4, 3, 2, 1, 0]"],
                    attrs: {frames: "7", interval_s: "0.1", span_s: "0.6"}}
  bevformer_7f_03: {label: BEVFormer 7 x 0.3 s, config: ../configs/experiment/bevformer.yaml,
                    set: [data.temporal.queue_length=19, data.temporal.interval=3,
                          "data.temporal.test_offsets=[18, 15, 12, 9, 6, 3, 0]"],
                    attrs: {frames: "7", interval_s: "0.3", span_s: "1.8"}}
  # Beyond the paper.
  cvtocc_copies: {label: CVT-Occ with copies of the current frame (zero parallax),
                  config: ../configs/experiment/cvtocc.yaml, set: [model.fusion.history_source=current_copies],
                  attrs: {history: "copies of the current frame", line_of_sight: ego origin}}
  cvtocc_camera_centre: {label: CVT-Occ with camera-centre rays, config: ../configs/experiment/cvtocc.yaml,
                         set: [model.fusion.line_of_sight=camera_centre],
                         attrs: {history: frames, line_of_sight: camera centre}}
  # A diagnostic (issue 33), added 2026-12-23 before any run of it: each history frame's ground-truth labels as
  # its BEV (docs/results.md §4), the cost volume and gate unchanged.
  cvtocc_oracle: {label: CVT-Occ with an oracle history (the labels), config: ../configs/experiment/cvtocc.yaml,
                  set: [model.fusion.history_source=oracle_labels],
                  attrs: {history: ground-truth labels, line_of_sight: ego origin}}
  # A control (issue 35), added 2026-12-23 before any run of it: SOLOFusion with the authors' parts but one
  # stream of scenes, as it trained before, so that the runs tell what the eight streams move.
  solofusion_one_stream: {label: SOLOFusion with one stream of scenes, config: ../configs/experiment/solofusion.yaml,
                          set: [data.temporal.streams=1],
                          attrs: {history: "streamed, 1 stream", line_of_sight: "–"}}

tables:
  table1:
    title: "Table 1: temporal fusion methods (7 frames, 0.5 s apart)"
    kind: classes
    cells: [wotsa, bevformer, solofusion, warp_concat, cvtocc]
    paper:
      wotsa: {miou: 23.87, class:GENERAL_OBJECT: 7.50, class:VEHICLE: 34.54, class:PEDESTRIAN: 21.07, class:SIGN: 9.69,
              class:BICYCLIST: 20.96, class:TRAFFIC_LIGHT: 11.48, class:POLE: 11.48, class:CONSTRUCTION_CONE: 14.06,
              class:BICYCLE: 14.51, class:BUILDING: 23.14, class:VEGETATION: 21.82, class:TREE_TRUNK: 8.57,
              class:ROAD: 78.45, class:WALKABLE: 56.89}
      bevformer: {miou: 24.58, class:GENERAL_OBJECT: 7.18, class:VEHICLE: 36.06, class:PEDESTRIAN: 21.00, class:SIGN: 9.76,
                  class:BICYCLIST: 20.23, class:TRAFFIC_LIGHT: 12.61, class:POLE: 14.52, class:CONSTRUCTION_CONE: 14.70,
                  class:BICYCLE: 16.06, class:BUILDING: 23.98, class:VEGETATION: 22.50, class:TREE_TRUNK: 9.39,
                  class:ROAD: 79.11, class:WALKABLE: 57.04}
      solofusion: {miou: 24.73, class:GENERAL_OBJECT: 4.97, class:VEHICLE: 32.45, class:PEDESTRIAN: 18.28, class:SIGN: 10.33,
                   class:BICYCLIST: 17.14, class:TRAFFIC_LIGHT: 8.07, class:POLE: 17.83, class:CONSTRUCTION_CONE: 16.23,
                   class:BICYCLE: 19.3, class:BUILDING: 31.49, class:VEGETATION: 28.98, class:TREE_TRUNK: 16.93,
                   class:ROAD: 70.95, class:WALKABLE: 53.28}
      warp_concat: {miou: 25.07, class:GENERAL_OBJECT: 6.2, class:VEHICLE: 36.17, class:PEDESTRIAN: 20.95, class:SIGN: 9.56,
                    class:BICYCLIST: 20.58, class:TRAFFIC_LIGHT: 12.82, class:POLE: 16.24, class:CONSTRUCTION_CONE: 14.31,
                    class:BICYCLE: 16.78, class:BUILDING: 25.14, class:VEGETATION: 23.56, class:TREE_TRUNK: 12.81,
                    class:ROAD: 79.04, class:WALKABLE: 56.83}
      cvtocc: {miou: 27.37, class:GENERAL_OBJECT: 7.44, class:VEHICLE: 41.0, class:PEDESTRIAN: 23.93, class:SIGN: 11.92,
               class:BICYCLIST: 20.81, class:TRAFFIC_LIGHT: 12.07, class:POLE: 18.03, class:CONSTRUCTION_CONE: 16.88,
               class:BICYCLE: 21.37, class:BUILDING: 29.4, class:VEGETATION: 27.42, class:TREE_TRUNK: 14.67,
               class:ROAD: 79.12, class:WALKABLE: 59.09}
  table2:
    title: "Table 2: frames x interval and CVT supervision (CVT-Occ)"
    kind: summary
    columns: [exp, frames, interval_s, span_s, cvt_supervision]
    cells: [cvtocc_3f_01, cvtocc_3f_03, cvtocc_7f_01, cvtocc_7f_03, cvtocc, cvtocc_no_cvt_loss]
    paper:
      cvtocc_3f_01: {miou: 25.15}
      cvtocc_3f_03: {miou: 25.86}
      cvtocc_7f_01: {miou: 25.80}
      cvtocc_7f_03: {miou: 26.46}
      cvtocc: {miou: 27.37}
      cvtocc_no_cvt_loss: {miou: 26.81}
  fig4:
    title: "Fig. 4: mIoU against the time span (7 frames)"
    kind: curve
    x: span_s
    x_label: time span of the history (s)
    series:
      BEVFormer: [bevformer_7f_01, bevformer_7f_03, bevformer]
      CVT-Occ: [cvtocc_7f_01, cvtocc_7f_03, cvtocc]
  table3:
    title: "Table 3: binary occupancy, range and ego speed"
    kind: splits
    cells: [bevformer, warp_concat, cvtocc]
    paper:
      bevformer: {miou: 24.58, occupied_iou: 55.74, free_iou: 86.54, near_miou: 27.09, far_miou: 21.24, fast_miou: 24.73, slow_miou: 24.22}
      warp_concat: {miou: 25.07, occupied_iou: 56.57, free_iou: 86.96, near_miou: 28.21, far_miou: 21.16, fast_miou: 26.27, slow_miou: 24.44}
      cvtocc: {miou: 27.37, occupied_iou: 62.95, free_iou: 90.46, near_miou: 30.85, far_miou: 22.67, fast_miou: 27.9, slow_miou: 26.79}
  beyond:
    title: "Beyond the paper: parallax against capacity, and the line of sight"
    kind: summary
    columns: [history, line_of_sight]
    cells: [wotsa, cvtocc_copies, cvtocc, cvtocc_camera_centre, cvtocc_oracle, solofusion, solofusion_one_stream]
    note: >-
      The zero-parallax control keeps CVT-Occ's parameters, slots and training, but every history slot holds a
      (detached) copy of the current frame's BEV with the current pose, so the cost volume sees no motion. The
      camera-centre run moves the line-of-sight scales about the optical centre of the camera that sees each
      voxel (the paper's wording) instead of the ego origin (the authors' code).

  volume:
    title: "Beyond the paper: how much each method predicts occupied (a diagnostic)"
    kind: volume
    cells: [wotsa, bevformer, solofusion, warp_concat, cvtocc, cvtocc_copies, cvtocc_no_cvt_loss, cvtocc_camera_centre]
    note: >-
      From each run's confusion matrix over the evaluated voxels: the voxels a method predicts occupied (any
      class) as a percentage of the voxels occupied in the ground truth (100 = as many), the share of free voxels
      it calls occupied and of occupied voxels it calls free, and the same volume per class for the classes some
      method predicts at all. Runs counts the records that carry the matrix: records are given it from their
      run folders by `cvtocc experiment refresh`, so runs made on another machine before the matrix was recorded
      have none.

claims:
  - {text: BEVFormer (TSA) beats BEVFormer w/o TSA, table: table1, terms: [[1, bevformer, miou], [-1, wotsa, miou]]}
  - {text: WarpConcat beats BEVFormer w/o TSA, table: table1, terms: [[1, warp_concat, miou], [-1, wotsa, miou]]}
  - {text: CVT-Occ beats BEVFormer w/o TSA, table: table1, terms: [[1, cvtocc, miou], [-1, wotsa, miou]]}
  - {text: WarpConcat beats BEVFormer, table: table1, terms: [[1, warp_concat, miou], [-1, bevformer, miou]]}
  - {text: CVT-Occ beats BEVFormer, table: table1, terms: [[1, cvtocc, miou], [-1, bevformer, miou]]}
  - {text: CVT-Occ beats WarpConcat, table: table1, terms: [[1, cvtocc, miou], [-1, warp_concat, miou]]}
  # Added 2026-12-18 with the SOLOFusion baseline (issue 14), before its runs: the paper's Table 1 order around it.
  - {text: SOLOFusion beats BEVFormer w/o TSA, table: table1, terms: [[1, solofusion, miou], [-1, wotsa, miou]]}
  - {text: CVT-Occ beats SOLOFusion, table: table1, terms: [[1, cvtocc, miou], [-1, solofusion, miou]]}
  - {text: WarpConcat beats SOLOFusion, table: table1, terms: [[1, warp_concat, miou], [-1, solofusion, miou]]}
  - {text: "More frames help: (c) 7 x 0.1 s beats (a) 3 x 0.1 s", table: table2, terms: [[1, cvtocc_7f_01, miou], [-1, cvtocc_3f_01, miou]]}
  - {text: "A longer interval helps at 3 frames: (b) beats (a)", table: table2, terms: [[1, cvtocc_3f_03, miou], [-1, cvtocc_3f_01, miou]]}
  - {text: "A longer interval helps at 7 frames: (d) 0.3 s beats (c) 0.1 s", table: table2, terms: [[1, cvtocc_7f_03, miou], [-1, cvtocc_7f_01, miou]]}
  - {text: "A longer interval helps at 7 frames: (e) 0.5 s beats (d) 0.3 s", table: table2, terms: [[1, cvtocc, miou], [-1, cvtocc_7f_03, miou]]}
  - {text: "CVT supervision helps: (e) beats (f)", table: table2, terms: [[1, cvtocc, miou], [-1, cvtocc_no_cvt_loss, miou]]}
  - {text: "CVT-Occ gains from a longer span: 3.0 s beats 0.6 s", table: fig4, terms: [[1, cvtocc, miou], [-1, cvtocc_7f_01, miou]]}
  - {text: "CVT-Occ gains more from the span than BEVFormer (3.0 s minus 0.6 s)", table: fig4,
     terms: [[1, cvtocc, miou], [-1, cvtocc_7f_01, miou], [-1, bevformer, miou], [1, bevformer_7f_01, miou]]}
  - {text: CVT-Occ beats BEVFormer on binary Non-Free IoU, table: table3, terms: [[1, cvtocc, occupied_iou], [-1, bevformer, occupied_iou]]}
  - {text: CVT-Occ beats BEVFormer on binary Free IoU, table: table3, terms: [[1, cvtocc, free_iou], [-1, bevformer, free_iou]]}
  - {text: "CVT-Occ's gain over BEVFormer is larger near ([0, 20] m) than far", table: table3,
     terms: [[1, cvtocc, near_miou], [-1, bevformer, near_miou], [-1, cvtocc, far_miou], [1, bevformer, far_miou]]}
  - {text: "CVT-Occ's gain over BEVFormer is larger in fast than in slow scenes", table: table3,
     terms: [[1, cvtocc, fast_miou], [-1, bevformer, fast_miou], [-1, cvtocc, slow_miou], [1, bevformer, slow_miou]]}
  - {text: "(beyond) CVT-Occ beats its zero-parallax control: the gain needs parallax", table: beyond,
     terms: [[1, cvtocc, miou], [-1, cvtocc_copies, miou]]}
  - {text: "(beyond) the zero-parallax control beats the single-frame model: capacity alone helps", table: beyond,
     terms: [[1, cvtocc_copies, miou], [-1, wotsa, miou]]}
  - {text: "(beyond) camera-centre rays beat ego-origin rays", table: beyond,
     terms: [[1, cvtocc_camera_centre, miou], [-1, cvtocc, miou]]}
  # Registered with the oracle cell (issue 33, 2026-12-23), before its runs.
  - {text: "(diagnostic) CVT-Occ with an oracle history beats CVT-Occ", table: beyond,
     terms: [[1, cvtocc_oracle, miou], [-1, cvtocc, miou]]}
  # Registered with issue 35 (2026-12-23), before the SOLOFusion cell's re-run on the authors' parts and streams:
  # the paper's Table 1 puts SOLOFusion (24.73) above BEVFormer (24.58); and the control's claim.
  - {text: SOLOFusion beats BEVFormer, table: table1, terms: [[1, solofusion, miou], [-1, bevformer, miou]]}
  - {text: "(beyond) SOLOFusion trains better on eight streams than on one", table: beyond,
     terms: [[1, solofusion, miou], [-1, solofusion_one_stream, miou]]}
