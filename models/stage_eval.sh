#!/bin/bash
# Score a three-class training checkpoint on the tuning set (40 frames of seed 555, KITTI rig):
# release it (int8), graft the shipped model's refiners (Car; Pedestrian and Cyclist), sc-ros detect, sc-ros eval.
#   models/stage_eval.sh CHECKPOINT OUT_DIR      e.g. models/stage_eval.sh /work/runs/r18_rigs3_s3/last.pt out/s3
# REFINER=FILE grafts FILE's refiner instead, with the classes it was trained on (sc-ros train-refiner);
# TUNE=DIR scores another KITTI-layout folder (its ImageSets/val.txt), THRESHOLD=T sets the score threshold.
set -euo pipefail
SRC=${1:?checkpoint}; OUT=${2:?output folder}
PY=${PY:-.venv/bin/python}; SC=${SC:-.venv/bin/sc-ros}; TUNE=${TUNE:-/tmp/tune555_40}
mkdir -p "$OUT"
"$PY" - "$SRC" "$OUT" "${REFINER:-}" <<'PY'
import sys, torch
from sc_ros.model.checkpoint import save_release, write_checkpoint
rel = save_release(sys.argv[1], f"{sys.argv[2]}/release.pt")
ck = torch.load(rel, weights_only=False)
src = sys.argv[3] or "models/stereo_centernet_r18_synth.pt"
ck["dims_refiner"] = torch.load(src, weights_only=False)["dims_refiner"]  # one entry or one per class group
write_checkpoint(f"{sys.argv[2]}/with_refiner.pt", ck)
PY
[ -d "$TUNE" ] || "$SC" synth --out "$TUNE" --frames 40 --seed 555 --val-fraction 1.0
"$SC" detect --checkpoint "$OUT/with_refiner.pt" --data "$TUNE" --split val --out "$OUT/pred" \
  ${THRESHOLD:+--score-threshold "$THRESHOLD"}
"$SC" eval --gt "$TUNE/training/label_2" --pred "$OUT/pred" --split "$TUNE/ImageSets/val.txt" --json "$OUT/eval.json" \
  | tee "$OUT/eval.txt"
