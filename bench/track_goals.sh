#!/bin/bash
# Issue 21 tracking figures (README "Tracking"): 10 drives of 100 frames of seed SEED (default
# 2121; no tuning used 2121 or 7373), the first FRAMES frames of sequences SEQS, the shipped
# model; tracker with odometry, in the camera frame, and the detector's fresh ids.
# Usage: [SEED=S] bench/track_goals.sh [FRAMES] [SEQS] [OUT] (defaults 40, 0000..0006,
# out/track_goals); SC = the sc-ros command (default .venv/bin/sc-ros); CKPT = another model file.
# Detection is the slow part (~0.5-7 s a frame).
set -e
FRAMES=${1:-40}
SEQS=${2:-0000,0001,0002,0003,0004,0005,0006}
OUT=${3:-out/track_goals}
SC=${SC:-.venv/bin/sc-ros}   # e.g. SC="/path/.venv/bin/python -m sc_ros.cli" from a worktree
SEED=${SEED:-2121}
[ -d "$OUT/seq" ] || $SC synth --out "$OUT/seq" --sequence 10 --frames 100 --seed "$SEED" --workers 2
[ -f "$OUT/det/${SEQS##*,}.txt" ] || $SC detect --track ${CKPT:+--checkpoint "$CKPT"} --data "$OUT/seq" --split "$SEQS" --limit "$FRAMES" --out "$OUT/det"
# ground truth cut to the frames that were detected
mkdir -p "$OUT/gt/training/label_02"
cp -r "$OUT/seq/training/pose" "$OUT/seq/training/times" "$OUT/seq/training/calib" "$OUT/gt/training/"
for f in "$OUT"/seq/training/label_02/*.txt; do awk -v n="$FRAMES" '$1 < n' "$f" > "$OUT/gt/training/label_02/$(basename "$f")"; done
$SC track --detections "$OUT/det/detections" --data "$OUT/seq" --out "$OUT/odom"
$SC track --detections "$OUT/det/detections" --data "$OUT/seq" --out "$OUT/cam" --no-odometry
echo "== tracker + odometry";  $SC eval-tracking --gt "$OUT/gt" --pred "$OUT/odom" --seqs "$SEQS" --json "$OUT/odom.json"
echo "== tracker, camera frame (relative velocities)"
$SC eval-tracking --gt "$OUT/gt" --pred "$OUT/cam" --seqs "$SEQS" --relative-velocity --json "$OUT/cam.json"
echo "== fresh id per detection"; $SC eval-tracking --gt "$OUT/gt" --pred "$OUT/det/detections" --seqs "$SEQS"
echo "== camera-frame tracker, parked cars (over ground):"
$SC eval-tracking --gt "$OUT/gt" --pred "$OUT/cam" --seqs "$SEQS" --classes Car | grep "speed stationary"
