#!/usr/bin/env bash
# One recipe probe of docs/results.md §1: train CONFIG on the demo data (DATA, default work_dirs/demo/data from
# `make demo` or `cvtocc synth --preset tiny`; the probes of §1 ran on the first demo data, which
# `cvtocc synth --preset tiny --scenes 6` writes) with the given --set overrides, evaluate it, print one line.
#   scripts/recipe_probe.sh CONFIG NAME [--set key=value ...]     (SEED=0 by default; BUILD_DIR=build)
set -euo pipefail
B=${BUILD_DIR:-build}/cvtocc
D=${DATA:-work_dirs/demo/data}
CFG=$1; NAME=$2; shift 2
W=work_dirs/recipe/$NAME
rm -rf "$W"; mkdir -p "$W"
"$B" --seed "${SEED:-0}" --log-level warn train --config "$CFG" --data "$D" --work-dir "$W" "$@" > /dev/null 2> "$W/stderr.log"
"$B" --log-level warn eval --config "$CFG" --data "$D" --ckpt "$W/model.safetensors" --out "$W/eval" "$@" > /dev/null 2>> "$W/stderr.log"
python3 - "$W" "$NAME" <<'PY'
import json, sys
w, name = sys.argv[1], sys.argv[2]
r = json.load(open(w + "/eval/report.json"))
s = r["splits"]
steps = [json.loads(l) for l in open(w + "/train.jsonl")]
t = sum(x["step_seconds"] for x in steps)
print(f"{name:24s} mIoU {100*r['miou']:6.2f}  Non-Free {100*s['binary']['occupied_iou']:6.2f}  "
      f"Free {100*s['binary']['free_iou']:6.2f}  steps {len(steps)}  train {t:6.1f} s")
PY
