#!/usr/bin/env python3
"""What evaluation costs per method, from the committed run records (issue 34: "say what it costs per method").

    python3 tools/eval_cost.py [--grids parallax long] [--machine AMD]

For each cell of the grids' full tiers: the streaming pass per frame (the predictor's own seconds per frame, the
network with its history), the whole evaluation per frame (loading, the pass, scoring), and each history
ablation's evaluation per frame, mean over the cell's records that ran on a machine whose name contains --machine.
Wall times: a record made while another job shared the cores reads slower than it ran.
"""
import argparse
import collections
import glob
import json
import os
import statistics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grids", nargs="+", default=["parallax", "long"])
    ap.add_argument("--machine", default="AMD")
    a = ap.parse_args()
    rows = collections.defaultdict(list)
    for grid in a.grids:
        for path in sorted(glob.glob(os.path.join(ROOT, "experiments", "records", grid, "full", "*", "seed_*.json"))):
            with open(path) as f:
                r = json.load(f)
            if a.machine not in str(r.get("machine")):
                continue
            e = r["eval"]
            per_frame = e.get("streaming", {}).get("seconds_per_frame", {}).get("mean")
            if per_frame is None or not e.get("frames"):
                continue
            ablations = {k: v["wall_seconds"] / e["frames"] for k, v in (r.get("history_ablations") or {}).items()
                         if v.get("wall_seconds")}
            rows[(grid, os.path.basename(os.path.dirname(path)))].append(
                (per_frame, e["wall_seconds"] / e["frames"], ablations, r["cvtocc"]["commit"]))
    print(f"{'grid':9} {'cell':16} {'runs':>4} {'pass s/frame':>12} {'eval s/frame':>12} "
          f"{'copies':>7} {'shuffled':>8} {'none':>6}  commits")
    for (grid, cell), v in sorted(rows.items()):
        def mean_of(name):
            xs = [x[2][name] for x in v if name in x[2]]
            return f"{statistics.mean(xs):.3f}" if xs else "–"
        print(f"{grid:9} {cell:16} {len(v):4d} {statistics.mean(x[0] for x in v):12.3f} "
              f"{statistics.mean(x[1] for x in v):12.3f} {mean_of('copies'):>7} {mean_of('shuffled'):>8} "
              f"{mean_of('none'):>6}  {' '.join(sorted({x[3] for x in v}))}")


if __name__ == "__main__":
    main()
