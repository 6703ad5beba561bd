#!/usr/bin/env bash
# The README's main job on the bundled synthetic default: generate the tiny synthetic dataset (32 scenes, 8 of
# them val), train tiny CVT-Occ for its fixed budget (configs/tiny: 6 epochs of 160 steps), evaluate it on the
# val scenes beside the class-prior baseline, render pictures, write the 3-D viewer, and print both reports.
#   scripts/demo.sh [BUILD_DIR] [DEMO_DIR]
set -euo pipefail
BUILD_DIR=${1:-build}
DEMO_DIR=${2:-work_dirs/demo}
CVTOCC="$BUILD_DIR/cvtocc"
CONFIG=configs/tiny/cvtocc.yaml
start=$(date +%s)

"$CVTOCC" synth --preset tiny --out "$DEMO_DIR/data" --force
"$CVTOCC" train --config "$CONFIG" --data "$DEMO_DIR/data" --work-dir "$DEMO_DIR/train" --force --log-level warn
"$CVTOCC" eval --config "$CONFIG" --data "$DEMO_DIR/data" --ckpt "$DEMO_DIR/train/model.safetensors" \
  --out "$DEMO_DIR/eval/cvtocc" --method "tiny CVT-Occ" --save-predictions --log-level warn > /dev/null
"$CVTOCC" baseline --config "$CONFIG" --data "$DEMO_DIR/data" --out "$DEMO_DIR/class_prior" --fit-split train --split val
"$CVTOCC" eval --config "$CONFIG" --data "$DEMO_DIR/data" --pred-dir "$DEMO_DIR/class_prior" \
  --out "$DEMO_DIR/eval/class_prior" --method "class prior (most frequent class per height)" --log-level warn > /dev/null
"$CVTOCC" render --config "$CONFIG" --data "$DEMO_DIR/data" --pred-dir "$DEMO_DIR/eval/cvtocc/predictions" \
  --log "$DEMO_DIR/train/train.jsonl" --out "$DEMO_DIR/render"
"$CVTOCC" view --config "$CONFIG" --data "$DEMO_DIR/data" --pred-dir "$DEMO_DIR/eval/cvtocc/predictions" \
  --method "tiny CVT-Occ" --out "$DEMO_DIR/viewer" --force

echo
for method in cvtocc class_prior; do
  echo "== $method: $DEMO_DIR/eval/$method/report.md"
  # The Table 3 row (mIoU, binary, range, speed) and the Table 1 row.
  sed -n '/^| mIoU | Non-Free/,/^$/p; /^| mIoU | \(RayIoU | \)\{0,1\}GENERAL/,/^$/p' "$DEMO_DIR/eval/$method/report.md"
done
echo "pictures: $DEMO_DIR/render/"
echo "3-D viewer: $DEMO_DIR/viewer/index.html (open it in a browser)"
echo "demo finished in $(( $(date +%s) - start )) s"
