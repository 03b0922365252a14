"""Markdown tables from the JSON files models/evaluate.sh writes (Car, percent)."""

import json
import sys
from pathlib import Path

DEFAULT_RUN = "kp-four_align-screened_orient-network"  # the detector's default setting


def main(out: str) -> None:
    runs = {p.stem: json.loads(p.read_text()) for p in sorted(Path(out).glob("kp-*.json"))}
    main_run = runs.get(DEFAULT_RUN)
    if main_run:
        print("| metric (Car, IoU 0.7) | R40 Easy | R40 Mod | R40 Hard | R11 Easy | R11 Mod | R11 Hard |")
        print("|---|---|---|---|---|---|---|")
        for m in ("stereo_left", "stereo_right", "stereo", "bbox", "aos", "bev", "3d"):
            if m in main_run["official"]["Car"]:
                d = main_run["official"]["Car"][m]
                print(f"| {m} | " + " | ".join(f"{d[r][k]:.2f}" for r in ("R40", "R11")
                                              for k in ("easy", "moderate", "hard")) + " |")
        print()
    if runs:
        _strategies(runs)
    kernels = {p.stem[7:]: json.loads(p.read_text()) for p in sorted(Path(out).glob("kernel-*.json"))}
    if kernels:
        print("| kernel | AP_2D Easy | AP_2D Mod | AP_2D Hard | AP_BEV@0.7 Mod | AP_3D@0.7 Mod | AP_3D@0.5 Mod |")
        print("|---|---|---|---|---|---|---|")
        for name, r in kernels.items():
            c, lo = r["official"]["Car"], r["loose"]["Car"]
            b = c["bbox"]["R40"]
            print(f"| {name} | {b['easy']:.2f} | {b['moderate']:.2f} | {b['hard']:.2f} | "
                  f"{c['bev']['R40']['moderate']:.2f} | {c['3d']['R40']['moderate']:.2f} | "
                  f"{lo['3d']['R40']['moderate']:.2f} |")


def _strategies(runs: dict) -> None:
    print("| keypoints | alignment | orientation | refiner | AP_3D@0.7 Mod R40 | AP_BEV@0.7 Mod R40 "
          "| AP_3D@0.5 Mod R40 | AP_2D Mod R40 |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in runs.items():
        kp, rest = name[3:].split("_align-")
        al, orient = rest.split("_orient-")
        orient, _, refiner = orient.partition("_refiner-")
        c, lo = r["official"]["Car"], r["loose"]["Car"]
        print(f"| {kp} | {al} | {orient} | {refiner or 'on'} | {c['3d']['R40']['moderate']:.2f} | "
              f"{c['bev']['R40']['moderate']:.2f} | "
              f"{lo['3d']['R40']['moderate']:.2f} | {c['bbox']['R40']['moderate']:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "out/eval")
