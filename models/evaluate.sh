#!/usr/bin/env bash
# Reproduce the accuracy and ablation tables of README.md / models/README.md:
#   models/evaluate.sh [MODEL] [VAL_DIR] [OUT_DIR]
# The held-out val set is synthetic, generated with a seed the model never saw (777).
set -euo pipefail
cd "$(dirname "$0")/.."
MODEL=${1:-models/stereo_centernet_r18_synth.pt}
VAL=${2:-out/synth_val_seed777}
OUT=${3:-out/eval}
LIMIT=${LIMIT:-}
SC=.venv/bin/sc-ros
[ -d "$VAL/training" ] || $SC synth --out "$VAL" --frames 150 --seed 777 --val-fraction 1.0
mkdir -p "$OUT"
# keypoints alignment orientation [refiner off]; the first line is the default setting.
for cfg in "four screened network" "four screened network off" "four none network" "four all network" \
           "one screened network" "none screened network" "all_vertices screened network" "four screened solve" \
           "four none solve" "one screened solve" "none screened solve" "all_vertices screened solve"; do
  set -- $cfg
  name="kp-$1_align-$2_orient-$3${4:+_refiner-$4}"
  rm -rf "${OUT:?}/$name"
  $SC detect --checkpoint "$MODEL" --data "$VAL" --split val --out "$OUT/$name" --keypoints "$1" --align "$2" \
    --orientation "$3" ${4:+--no-dims-refiner} ${LIMIT:+--limit $LIMIT}
  $SC eval --gt "$VAL/training/label_2" --pred "$OUT/$name" --split "$VAL/ImageSets/val.txt" \
    --pred-right "$OUT/$name/right" --classes Car --json "$OUT/$name.json" > "$OUT/$name.txt"
done
.venv/bin/python models/tabulate.py "$OUT"
echo
.venv/bin/python models/error_analysis.py "$VAL/training/label_2" "$OUT/kp-four_align-screened_orient-network"
