#!/usr/bin/env bash
# Aspect-ratio vs radius kernel ablation: two from-scratch runs identical but for
# model.kernel, each evaluated on the held-out synthetic val set (seed 777):
#   models/kernel_ablation.sh [VAL_DIR] [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
VAL=${1:-out/synth_val_seed777}
OUT=${2:-out/kernel_ablation}
SC=.venv/bin/sc-ros
[ -d "$VAL/training" ] || $SC synth --out "$VAL" --frames 150 --seed 777 --val-fraction 1.0
mkdir -p "$OUT"
for kernel in aspect radius; do
  run=runs/kernel_$kernel
  [ -f "$run/model.pt" ] || $SC train --config config/train/r18_kernel_ablation.yaml --out "$run" \
    model.kernel=$kernel --quiet
  rm -rf "${OUT:?}/$kernel"
  $SC detect --checkpoint "$run/model.pt" --data "$VAL" --split val --out "$OUT/$kernel"
  $SC eval --gt "$VAL/training/label_2" --pred "$OUT/$kernel" --split "$VAL/ImageSets/val.txt" \
    --pred-right "$OUT/$kernel/right" --classes Car --json "$OUT/kernel-$kernel.json" > "$OUT/kernel-$kernel.txt"
done
.venv/bin/python models/tabulate.py "$OUT"
