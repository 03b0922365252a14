"""``sc-ros export``: the network to ONNX or OpenVINO IR, checked against torch.

    sc-ros export --checkpoint models/stereo_centernet_r18_synth.pt --out r18.onnx [--format onnx]
    sc-ros export --checkpoint models/stereo_centernet_r18_synth.pt --out r18.xml --format openvino
    sc-ros export --checkpoint models/stereo_centernet_r18_synth.pt --out r18_int8.xml --int8

The exported graph takes ``left`` and ``right`` float32 (B, 3, H, W) RGB 0..255 tensors
(normalisation is inside; H, W default to the model's input size) and returns the ACTIVATED
head maps (:func:`heads.activate`: sigmoid heatmaps, ``1/sigmoid - 1`` right width), one
output per head, named after the heads, in :meth:`ModelConfig.head_spec` order; decode them
with :func:`sc_ros.model.decode.decode`. Batch size is dynamic; BatchNorm is folded into the
convolutions first (as the torch inference path runs). ``--format openvino`` writes the IR
pair ``X.xml`` + ``X.bin`` (fp32 weights, not compressed to fp16).

Export uses torch's TorchScript-based ONNX exporter (opset 17), which needs the ``onnx``
package; the result is checked with ``onnx.checker`` and then run on random inputs in the
format's own runtime (onnxruntime for ONNX, OpenVINO for IR) and compared with torch fp32
**per head, relative to that head's output scale**: for each head the max absolute
difference divided by the head's max absolute torch output must stay <= ``REL_TOL`` (1e-3).
An absolute tolerance does not fit heads whose outputs are probabilities, metres and pixels
at once (the shipped model's pixel-offset heads differ by ~1.5e-4 absolute, ~1e-6 of their
scale, from float summation order alone). Nothing is written when the check fails.
DLA-34's deformable convolutions export as GridSample + MatMul (opset >= 16).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .config import ModelConfig
from .heads import activate

REL_TOL = 1e-3
# int8 (OpenVINO, --int8): quantisation error, not summation order, so a tolerance of another
# kind; checked on generator frames (seed INT8_CHECK_SEED, not the calibration seed) rather than
# random noise, which a network calibrated on images quantises badly. Measured on the shipped
# model: worst head 0.065 of its scale.
INT8_REL_TOL = 0.15
INT8_CHECK_SEED = 4343
FORMATS = ("onnx", "openvino")


class ExportError(RuntimeError):
    pass


class ExportWrapper(nn.Module):
    """(left, right) -> tuple of activated head maps in ``head_spec`` order."""

    def __init__(self, model: nn.Module, cfg: ModelConfig) -> None:
        super().__init__()
        self.model = model
        self.names = tuple(cfg.head_spec())

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = activate(self.model(left, right))
        return tuple(out[n] for n in self.names)


def write_onnx(module: nn.Module, inputs: Sequence[torch.Tensor], input_names: Sequence[str],
               output_names: Sequence[str], path: str | os.PathLike, opset: int = 17) -> Path:
    """Trace ``module`` (eval, fp32) on ``inputs`` into ``path`` with a dynamic batch axis on every
    input and output; ``onnx.checker`` passes. Writes ``path`` directly (callers write to a
    temporary name and rename)."""
    try:
        import onnx
    except ImportError as e:
        raise ExportError("ONNX export needs the 'onnx' package, which is not installed "
                          "(pip install onnx)") from e
    path = Path(path)
    dyn = {n: {0: "batch"} for n in (*input_names, *output_names)}
    # eval() on the module itself: torch.onnx.export restores the module's own mode afterwards,
    # and a new wrapper is in training mode, which would put BatchNorm back into batch statistics.
    module = module.eval()
    with torch.no_grad():
        torch.onnx.export(module, tuple(inputs), str(path), dynamo=False, opset_version=opset,
                          input_names=list(input_names), output_names=list(output_names), dynamic_axes=dyn)
    onnx.checker.check_model(onnx.load(str(path)))
    return path


def onnx_to_openvino(onnx_path: str | os.PathLike, xml_path: str | os.PathLike) -> Path:
    """Convert an ONNX file to OpenVINO IR (``xml_path`` and the ``.bin`` beside it), fp32 weights."""
    try:
        import openvino as ov
    except ImportError as e:
        raise ExportError("OpenVINO export needs the 'openvino' package, which is not installed "
                          "(pip install openvino==2026.4.1)") from e
    xml_path = Path(xml_path)
    ov.save_model(ov.convert_model(str(onnx_path)), str(xml_path), compress_to_fp16=False)
    return xml_path


def network_inputs(cfg: ModelConfig, width: int | None = None, height: int | None = None,
                   seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random (1, 3, H, W) left/right 0..255 inputs at the export size (multiples of 32)."""
    w = int(width or cfg.input_width)
    h = int(height or cfg.input_height)
    if w % 32 or h % 32:
        raise ExportError(f"export size {w}x{h}: both sides must be multiples of 32")
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, 3, h, w, generator=g) * 255, torch.rand(1, 3, h, w, generator=g) * 255


def head_differences(got: Sequence[np.ndarray], want: Sequence[torch.Tensor], names: Sequence[str]) -> dict:
    """Per head: ``{"max_abs": ..., "scale": max |torch|, "rel": max_abs / scale}``."""
    out = {}
    for n, a, b in zip(names, got, want):
        b = b.detach().float().numpy()
        d = float(np.abs(np.asarray(a, np.float32) - b).max()) if b.size else 0.0
        scale = float(np.abs(b).max()) if b.size else 0.0
        out[n] = {"max_abs": d, "scale": scale, "rel": d / max(scale, 1e-12)}
    return out


def run_artefact(path: Path, fmt: str, feeds: dict[str, np.ndarray], names: Sequence[str]) -> list[np.ndarray]:
    """Outputs ``names`` of an exported file in its own runtime, CPU, fp32."""
    if fmt == "onnx":
        import onnxruntime as ort

        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        return sess.run(list(names), feeds)
    import openvino as ov

    cm = ov.Core().compile_model(str(path), "CPU", {"INFERENCE_PRECISION_HINT": "f32"})
    res = cm(feeds)
    return [np.array(res[cm.output(n)]) for n in names]


def export(model: nn.Module, cfg: ModelConfig, path: str | os.PathLike, fmt: str = "onnx",
           width: int | None = None, height: int | None = None, opset: int = 17, check: bool = True,
           seed: int = 0, int8: bool = False) -> dict:
    """Export the network (BatchNorm folded) as ``fmt`` and check it (module doc). ``int8``
    (openvino only): the IR is quantised as ``precision int8`` runs it (:mod:`.quantize`) and
    checked on generator frames against ``INT8_REL_TOL``.

    Returns ``{"path", "format", "checked_with" (runtime name or None), "heads" (per-head
    differences, :func:`head_differences`) , "max_rel_diff"}``. Atomic: the final files appear
    only after the check passes.
    """
    from .infer import fold_batchnorm

    if fmt not in FORMATS:
        raise ExportError(f"format must be one of {FORMATS}, got {fmt!r}")
    if int8 and fmt != "openvino":
        raise ExportError("--int8 needs --format openvino (onnxruntime runs fp32 only here)")
    left, right = network_inputs(cfg, width, height, seed)
    tol = INT8_REL_TOL if int8 else REL_TOL
    wrapper = ExportWrapper(fold_batchnorm(model).float().to(memory_format=torch.contiguous_format), cfg).eval()
    path = Path(path)
    if fmt == "openvino" and path.suffix != ".xml":
        path = path.with_suffix(".xml")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(os.path.dirname(path) or ".") / f".{path.name}.tmp"
    shutil.rmtree(tmpdir, ignore_errors=True)
    tmpdir.mkdir()
    try:
        onnx_path = write_onnx(wrapper, (left, right), ("left", "right"), wrapper.names, tmpdir / "model.onnx", opset)
        art = onnx_path if fmt == "onnx" else onnx_to_openvino(onnx_path, tmpdir / "model.xml")
        if int8:
            from .quantize import calibration_feeds, int8_ir

            h, w = int(left.shape[2]), int(left.shape[3])
            art = int8_ir(art, tmpdir / "int8" / "model.xml", w, h)
            frame = calibration_feeds(w, h, n=1, seed=INT8_CHECK_SEED)[0]
            left, right = torch.from_numpy(frame["left"]), torch.from_numpy(frame["right"])
        result = {"path": str(path), "format": fmt, "checked_with": None, "heads": {}, "max_rel_diff": None,
                  "precision": "int8" if int8 else "f32", "tolerance": tol}
        if check:
            try:
                got = run_artefact(art, fmt, {"left": left.numpy(), "right": right.numpy()}, wrapper.names)
            except ImportError as e:
                raise ExportError(f"cannot check the {fmt} file: {e} (install it, or pass --no-check)") from e
            with torch.no_grad():
                want = wrapper(left, right)
            heads = head_differences(got, want, wrapper.names)
            worst = max(heads, key=lambda n: heads[n]["rel"])
            result.update(checked_with="onnxruntime" if fmt == "onnx" else "openvino", heads=heads,
                          max_rel_diff=heads[worst]["rel"])
            if heads[worst]["rel"] > tol:
                h = heads[worst]
                raise ExportError(f"{fmt} output of head {worst!r} differs from torch by {h['max_abs']:.3g} "
                                  f"= {h['rel']:.3g} of its scale {h['scale']:.3g} (> {tol}); nothing written")
        if fmt == "onnx":
            os.replace(art, path)
        else:  # the weights first: an .xml never names a missing .bin
            os.replace(art.with_suffix(".bin"), path.with_suffix(".bin"))
            os.replace(art, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return result


def export_onnx(model: nn.Module, cfg: ModelConfig, path: str | os.PathLike, width: int | None = None,
                height: int | None = None, opset: int = 17, check: bool = True, seed: int = 0) -> dict:
    """:func:`export` with ``fmt="onnx"``."""
    return export(model, cfg, path, "onnx", width, height, opset, check, seed)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="checkpoint written by sc-ros train")
    parser.add_argument("--out", help="output file (.onnx, or .xml for openvino: the .bin is written beside it)")
    parser.add_argument("--onnx", help="output .onnx file (same as --out with --format onnx)")
    parser.add_argument("--format", choices=FORMATS, default=None,
                        help="onnx (default) or openvino IR (default: from --out's suffix)")
    parser.add_argument("--width", type=int, default=None, help="input width (default: the model's)")
    parser.add_argument("--height", type=int, default=None, help="input height (default: the model's)")
    parser.add_argument("--opset", type=int, default=17)
    parser.add_argument("--no-check", action="store_true", help="skip running the file and comparing with torch")
    parser.add_argument("--int8", action="store_true",
                        help="openvino: quantise to int8 as precision int8 does (checked on generator frames)")


def run(args: argparse.Namespace) -> int:
    from .checkpoint import CheckpointError, load_model

    out = args.out or args.onnx
    if not out:
        print("error: give the output file with --out (or --onnx)", file=sys.stderr)
        return 2
    fmt = args.format or ("openvino" if Path(out).suffix == ".xml" else "onnx")
    if args.onnx and fmt != "onnx":
        print("error: --onnx writes ONNX; use --out with --format openvino", file=sys.stderr)
        return 2
    try:
        model, meta = load_model(args.checkpoint)
        res = export(model, meta["config"], out, fmt, args.width, args.height, args.opset, check=not args.no_check,
                     int8=args.int8)
    except (ExportError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if res["checked_with"] is None:
        extra = "; not run (--no-check)"
    else:
        worst = max(res["heads"].values(), key=lambda h: h["rel"])
        extra = (f"; checked with {res['checked_with']}: worst head differs by {worst['max_abs']:.2e} "
                 f"= {res['max_rel_diff']:.2e} of its output scale (tolerance {res['tolerance']})")
    print(f"wrote {res['path']} ({fmt}){extra}")
    return 0
