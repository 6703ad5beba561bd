#!/usr/bin/env bash
# Regenerates fuzz/corpus/ from files the project writes: a tiny synthetic dataset's manifest and label files
# (`cvtocc synth`), class-prior prediction files (`cvtocc baseline`), the .npy members of those archives, the
# shipped configs, and npy/safetensors files from write_seeds (the sanitizer build's fuzz/write_seeds).
#   fuzz/make_seed_corpus.sh [BUILD_DIR] [SANITIZER_BUILD_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${1:-build}
SAN_DIR=${2:-build-asan}
OUT=fuzz/corpus
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$BUILD_DIR/cvtocc" --log-level warn synth --preset tiny --scenes 2 --frames 3 --val-scenes 1 --out "$tmp/data" > /dev/null
"$BUILD_DIR/cvtocc" --log-level warn baseline --data "$tmp/data" --out "$tmp/pred" --split val > /dev/null
rm -rf "$OUT"
mkdir -p "$OUT"/{manifest_fuzzer,npz_fuzzer,npy_fuzzer,prediction_fuzzer,config_fuzzer,safetensors_fuzzer}
cp "$tmp/data/manifest.json" "$OUT/manifest_fuzzer/synthetic_tiny.json"
label=$(find "$tmp/data" -name '*.npz' | sort | head -1)
cp "$label" "$OUT/npz_fuzzer/labels.npz"
pred=$(find "$tmp/pred" -name '*.npz' | sort | head -1)
cp "$pred" "$OUT/npz_fuzzer/prediction.npz"
cp "$pred" "$OUT/prediction_fuzzer/class_prior.npz"
python3 - "$OUT/npz_fuzzer/labels.npz" "$OUT/npy_fuzzer" <<'PY'
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    for n in z.namelist():
        open(f"{sys.argv[2]}/label_{n}", "wb").write(z.read(n))
PY
for f in configs/tiny/*.yaml configs/experiment/*.yaml; do
  cp "$f" "$OUT/config_fuzzer/$(basename "$(dirname "$f")")_$(basename "$f")"
done
"$SAN_DIR/fuzz/write_seeds" "$OUT"
du -sh "$OUT"/*
