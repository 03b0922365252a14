"""``sc-ros <subcommand>``: one command-line entry for every offline job.

Each subcommand lives in the module that does the work; this file only wires
argparse sub-parsers to ``add_arguments(parser)`` / ``run(args) -> int`` pairs, imported
lazily so that ``sc-ros --help`` stays fast and a missing optional dependency of one
subcommand does not break the others.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# subcommand -> (module, one-line help). Modules expose add_arguments(p) and run(args).
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("sc_ros.data.synth_cli", "write a synthetic stereo dataset in the KITTI object layout"),
    "eval": ("sc_ros.eval.cli", "KITTI metrics of a result folder against label_2 ground truth"),
    "eval-tracking": ("sc_ros.eval.tracking_cli", "HOTA / CLEAR MOT (TrackEval) and velocity errors of tracks"),
    "train": ("sc_ros.train.loop", "train Stereo CenterNet from a config file"),
    "train-refiner": ("sc_ros.train.refiner", "train the dimension refiner of a checkpoint on a KITTI-layout folder"),
    "average": ("sc_ros.train.average", "weighted mean of the weights of several checkpoints of one network"),
    "export": ("sc_ros.model.export", "export the network to ONNX"),
    "detect": ("sc_ros.pipeline.detect_cli", "run the detector over a KITTI-layout folder"),
    "eval-rigs": ("sc_ros.pipeline.eval_rigs", "render frames through several stereo rigs, detect, score per rig"),
    "track": ("sc_ros.track.files", "track stored detection files of `sc-ros detect --track` again"),
    "bag": ("sc_ros.bag.tools", "rosbag2 / MCAP tools: info, process, replay, make-demo"),
}


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sc-ros", description="Stereo CenterNet tools")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        # Only the chosen subcommand's module is imported.
        if name == wanted:
            mod = importlib.import_module(module)
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except BrokenPipeError:
        # The reader went away (`sc-ros eval ... | head`): not an error of ours. Point stdout at
        # devnull so the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
