"""``sc-ros export``: the network to ONNX, checked against torch.

    sc-ros export --checkpoint runs/r18/model.pt --onnx r18.onnx [--width 1280 --height 384]

The exported graph takes ``left`` and ``right`` float32 (1, 3, H, W) RGB 0..255 tensors
(normalisation is inside) and returns the ACTIVATED head maps (:func:`heads.activate`:
sigmoid heatmaps, ``1/sigmoid - 1`` right width), one output per head, named after the
heads, in :meth:`ModelConfig.head_spec` order; decode them with
:func:`sc_ros.model.decode.decode`. Batch size is dynamic.

Export uses torch's TorchScript-based ONNX exporter (opset 17), which needs the ``onnx``
package; the result is checked with ``onnx.checker`` and, when ``onnxruntime`` is
installed, run on random inputs and compared with torch (fails above 1e-4 max abs
difference). DLA-34's deformable convolutions export as GridSample + MatMul (opset >= 16).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch
from torch import nn

from .config import ModelConfig
from .heads import activate

MAX_ABS_DIFF = 1e-4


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


def export_onnx(model: nn.Module, cfg: ModelConfig, path: str | os.PathLike, width: int | None = None,
                height: int | None = None, opset: int = 17, check: bool = True, seed: int = 0) -> dict:
    """Export and check; returns {"path", "checked_with", "max_abs_diff"}. Atomic write."""
    try:
        import onnx
    except ImportError as e:
        raise ExportError("ONNX export needs the 'onnx' package, which is not installed "
                          "(pip install onnx; onnxruntime as well for the numerical check)") from e
    w = int(width or cfg.input_width)
    h = int(height or cfg.input_height)
    if w % 32 or h % 32:
        raise ExportError(f"export size {w}x{h}: both sides must be multiples of 32")
    # eval() on the wrapper itself: torch.onnx.export restores the wrapper's own mode afterwards,
    # and a new module is in training mode, which would put BatchNorm back into batch statistics.
    wrapper = ExportWrapper(model.float().to(memory_format=torch.contiguous_format), cfg).eval()
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(1, 3, h, w, generator=g) * 255
    right = torch.rand(1, 3, h, w, generator=g) * 255
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    dyn = {"left": {0: "batch"}, "right": {0: "batch"}, **{n: {0: "batch"} for n in wrapper.names}}
    with torch.no_grad():
        torch.onnx.export(wrapper, (left, right), str(tmp), dynamo=False, opset_version=opset,
                          input_names=["left", "right"], output_names=list(wrapper.names), dynamic_axes=dyn)
    onnx.checker.check_model(onnx.load(str(tmp)))
    result = {"path": str(path), "checked_with": "onnx.checker", "max_abs_diff": None}
    if check:
        try:
            import onnxruntime as ort
        except ImportError:
            ort = None
        if ort is not None:
            sess = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
            got = sess.run(list(wrapper.names), {"left": left.numpy(), "right": right.numpy()})
            with torch.no_grad():
                want = wrapper(left, right)
            diff = max(float((torch.from_numpy(a) - b).abs().max()) for a, b in zip(got, want))
            result.update(checked_with="onnxruntime", max_abs_diff=diff)
            if diff > MAX_ABS_DIFF:
                tmp.unlink(missing_ok=True)
                raise ExportError(f"ONNX output differs from torch by {diff:.3g} (> {MAX_ABS_DIFF})")
    os.replace(tmp, path)
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="checkpoint written by sc-ros train")
    parser.add_argument("--onnx", required=True, help="output .onnx file")
    parser.add_argument("--width", type=int, default=None, help="input width (default: the model's)")
    parser.add_argument("--height", type=int, default=None, help="input height (default: the model's)")
    parser.add_argument("--opset", type=int, default=17)
    parser.add_argument("--no-check", action="store_true", help="skip the onnxruntime comparison")


def run(args: argparse.Namespace) -> int:
    from .checkpoint import CheckpointError, load_model

    try:
        model, meta = load_model(args.checkpoint)
        res = export_onnx(model, meta["config"], args.onnx, args.width, args.height, args.opset,
                          check=not args.no_check)
    except (ExportError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    diff = res["max_abs_diff"]
    extra = f", max |onnx - torch| = {diff:.2e}" if diff is not None else " (onnxruntime not installed: not run)"
    print(f"wrote {res['path']}; checked with {res['checked_with']}{extra}")
    return 0
