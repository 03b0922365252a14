"""Inference with the fastest numerics the machine offers.

:func:`select_precision` picks, for ``precision="auto"``:

- CUDA device: bf16 autocast (+ channels_last);
- CPU whose flags include AMX-BF16 or AVX512-BF16 (``/proc/cpuinfo`` flags, or torch's
  reported CPU capability "AVX512_BF16"/"AMX" where the flags cannot be read): bf16
  autocast + channels_last (measured here: ~4x faster than fp32 eager, ~1.5 % relative
  output error; bf16 without channels_last gains only 1.3x);
- otherwise exact fp32 (channels_last kept only where it helps: with fp32 on CPU it is
  neutral, so contiguous is used).

``precision="fp32"`` forces the exact path (tests always use it); ``"bf16"`` forces bf16.
:class:`Predictor` wraps a model: uint8 images in, :class:`Detections2D3D` out. It is the one
place that knows about inference engines: ``backend="torch"`` runs the network here,
``"openvino"`` / ``"onnxruntime"`` run its converted graph (:mod:`sc_ros.model.engines`: the
``auto`` rule, the conversion cache, the runners), and :meth:`Predictor.refiner_runner` runs the
second-stage refiner on the same backend. Callers (pipeline, node, bag tools, CLI) only choose.

``compile=True`` (opt-in, off by default) additionally runs the network through
``torch.compile`` (inductor, frozen weights; with bf16 the weights are cast to bf16). Measured
here about 1.3-2x faster than eager bf16 at 1280x384, but the first call compiles for 20-50 s
on 2 cores, so the product does not depend on it; any compile failure falls back to eager.
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .config import ModelConfig
from .decode import decode
from .detections import Detections2D3D
from .engines import PRECISIONS  # defined there, torch-free, for the parameter table
from .heads import activate
from .network import images_to_tensor

# Engines kept per predictor, one per input size (a node on one camera uses one; eval-rigs' four
# presets four); frames of further sizes run on torch (Predictor._start_fallback).
MAX_ENGINE_SIZES = 4
MAX_CACHED_SIZES = 8  # network conversions kept on disk per checkpoint (engines.prune_sizes)


def engine_precision(backend: str, precision: str = "auto") -> str:
    """An engine's inference precision for ``precision`` in ``PRECISIONS``: OpenVINO bf16 where asked
    for (``bf16``) or where ``auto`` finds bf16 units in the CPU, int8 where asked for, else f32;
    onnxruntime f32 only."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    if backend == "onnxruntime":
        if precision in ("bf16", "int8"):
            raise ValueError(f"backend onnxruntime runs fp32 only (precision {precision} asked for)")
        return "f32"
    if precision == "int8":
        return "int8"
    if precision == "bf16" or (precision == "auto" and cpu_has_fast_bf16()):
        return "bf16"
    return "f32"


@functools.lru_cache(maxsize=1)
def cpu_flags() -> frozenset[str]:
    """CPU feature flags from /proc/cpuinfo (empty where unreadable)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def cpu_has_fast_bf16() -> bool:
    """True where the CPU has bf16 matrix/dot-product units (AMX-BF16 or AVX512-BF16)."""
    flags = cpu_flags()
    if flags:
        return bool({"amx_bf16", "avx512_bf16"} & flags)
    cap = str(torch.backends.cpu.get_cpu_capability()).upper()
    return "AMX" in cap or "BF16" in cap


@dataclass(frozen=True)
class ExecutionPlan:
    """How to run the network: device, autocast dtype (None = exact fp32), memory format."""

    device: torch.device
    dtype: torch.dtype | None
    channels_last: bool

    @property
    def name(self) -> str:
        return ("bf16" if self.dtype == torch.bfloat16 else "fp32") + ("+channels_last" if self.channels_last else "")

    def autocast(self):
        if self.dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.dtype)


def select_precision(precision: str = "auto", device: str | torch.device = "cpu") -> ExecutionPlan:
    """The execution plan for ``precision`` in ``PRECISIONS`` on ``device`` (see module doc)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    device = torch.device(device)
    if precision == "auto":
        fast = device.type == "cuda" or (device.type == "cpu" and cpu_has_fast_bf16())
        precision = "bf16" if fast else "fp32"
    if precision == "bf16":
        return ExecutionPlan(device, torch.bfloat16, True)
    # fp32, and int8's torch side (an OpenVINO int8 network's fallback; torch has no int8 path here)
    return ExecutionPlan(device, None, device.type == "cuda")


class Predictor:
    """A model plus a backend and an execution plan: ``predict(lefts, rights)`` -> detections.

    Images are uint8 HxWx3 RGB (one image, a list, or an (N, H, W, 3) array), sides multiples
    of 32 (normally the configured input size; the pipeline pads/resizes). The network is
    fully convolutional, so another multiple-of-32 size also works (an engine backend converts
    once per size, cached).

    ``backend`` (:data:`~sc_ros.model.engines.BACKENDS`, rule for ``auto`` in
    :mod:`sc_ros.model.engines`): ``torch`` runs ``self.model`` eagerly; ``openvino`` /
    ``onnxruntime`` run the network converted at construction (cached on disk beside
    ``checkpoint``, the file the model came from; None: keyed by the state dict's hash, in the
    user cache dir). The chosen backend and why are logged once through ``log`` (default: one
    stderr line). ``precision`` for an engine: OpenVINO f32, or bf16 for ``auto`` on a CPU with
    bf16 units / for ``bf16``, or ``int8`` (post-training quantised network, opt-in,
    :mod:`sc_ros.model.quantize`; the refiner stays f32; on another backend int8 runs fp32, logged);
    onnxruntime fp32 only.
    """

    def __init__(self, model: torch.nn.Module, cfg: ModelConfig, precision: str = "auto",
                 device: str | torch.device = "cpu", compile: bool = False, backend: str = "torch",
                 checkpoint: str | os.PathLike | None = None, log: Callable[[str], None] | None = None,
                 max_engine_sizes: int = MAX_ENGINE_SIZES) -> None:
        from .engines import choose_backend, stderr_log

        if max_engine_sizes < 1:
            raise ValueError(f"max_engine_sizes must be >= 1, got {max_engine_sizes}")
        self.max_engine_sizes = int(max_engine_sizes)
        self.fallback_frames = 0  # forwards of input sizes beyond max_engine_sizes (run on torch)

        self.log = log if log is not None else stderr_log
        self.plan = select_precision(precision, device)
        self.cfg = cfg
        self.backend, why = choose_backend(backend, str(device))
        if precision == "int8" and self.backend != "openvino":
            why += f"; precision int8 runs on openvino only: {self.backend} fp32"
            precision = "fp32"
        self.device = str(device)
        self.engine_precision: str | None = None
        self.cache_reused: bool | None = None  # for an engine: the conversion came from the cache
        self._checkpoint = Path(checkpoint) if checkpoint is not None else None
        self._hash: str | None = None
        self._engines: dict[tuple[int, int], object] = {}
        # The network runs with BatchNorm folded into the convs (a copy; ``model`` is unchanged). An
        # engine needs the folded copy only to convert: on a cache hit it is never made.
        self._source = model
        self.model: torch.nn.Module | None = None
        self._input_dtype = torch.float32
        if self.backend != "torch":
            self.engine_precision = engine_precision(self.backend, precision)
            try:  # convert (or load from the cache) now, so the first frame pays nothing
                self._engine(cfg.input_height, cfg.input_width)
            except Exception as e:  # noqa: BLE001 - any engine failure: the torch path still works
                why = f"backend {self.backend}: conversion failed ({type(e).__name__}: {e}): running torch"
                self.backend, self.engine_precision = "torch", None
        if self.backend == "torch":
            self.model = self._torch_model()
        self._run = self.model
        cache = "" if self.cache_reused is None else (", conversion cached" if self.cache_reused else ", converted")
        self.log(f"inference backend {self.name}{cache}: {why}")
        if compile and self.backend == "torch":
            self._compile()

    @property
    def name(self) -> str:
        """The backend and its precision, e.g. ``torch fp32``, ``openvino f32``."""
        if self.backend == "torch":
            return f"torch {self.plan.name}"
        return f"{self.backend} {self.engine_precision}"

    # ---- engines ------------------------------------------------------------------------------
    def _key_prefix(self, part: str) -> str:
        """``<checkpoint stem>-<hash>-<part>-``: the start of every cache key of ``part``."""
        from .engines import file_sha256, state_sha256

        if self._hash is None:
            self._hash = file_sha256(self._checkpoint) if self._checkpoint else state_sha256(self._source)
        stem = self._checkpoint.stem if self._checkpoint else "model"
        return f"{stem}-{self._hash[:16]}-{part}-"

    def _key(self, part: str, w: int, h: int, precision: str | None = None) -> str:
        from .engines import CACHE_FORMAT

        prec = precision or self.engine_precision
        return f"{self._key_prefix(part)}{w}x{h}-{self.backend}-{prec}-v{CACHE_FORMAT}"

    def _build(self, module: Callable[[], torch.nn.Module], inputs, input_names, output_names, key: str,
               precision: str | None = None):
        from .engines import build_engine, cache_dir_for, prune_sizes, prune_stale

        cache_dir = cache_dir_for(self._checkpoint)
        runner, reused = build_engine(self.backend, precision or self.engine_precision, module, inputs, input_names,
                                      output_names, cache_dir, key, self.device, torch.get_num_threads(), self.log)
        beside = self._checkpoint is not None and cache_dir == self._checkpoint.resolve().parent / ".engine_cache"
        if not reused and beside:
            prune_stale(cache_dir, self._checkpoint.stem, self._hash)
            net = self._key_prefix("net")
            if key.startswith(net):
                prune_sizes(cache_dir, net, MAX_CACHED_SIZES)
        if self.cache_reused is None:
            self.cache_reused = reused
        return runner

    def _engine(self, h: int, w: int):
        runner = self._engines.get((h, w))
        if runner is None and len(self._engines) >= self.max_engine_sizes:
            return None  # the caller runs torch (forward)
        if runner is None:
            from .export import ExportWrapper

            def wrapper() -> ExportWrapper:
                return ExportWrapper(fold_batchnorm(self._source.cpu()).float(), self.cfg)

            example = (torch.zeros(1, 3, h, w), torch.zeros(1, 3, h, w))
            runner = self._build(wrapper, example, ("left", "right"), tuple(self.cfg.head_spec()),
                                 self._key("net", w, h))
            self._engines[(h, w)] = runner
        return runner

    def refiner_runner(self, refiner: torch.nn.Module,
                       part: str = "refiner") -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        """``run(crops, scalars) -> outputs`` for the second-stage refiner on this predictor's backend
        (float crops (N, 6, H, W) in [-1, 1], scalars (N, S); float32 (N, n_out) on the CPU for an
        engine, on the plan's device for torch). ``part`` names its conversion in the cache (one
        name per refiner of a checkpoint). An engine conversion failure falls back to torch with
        one log line."""
        if self.backend != "torch":
            try:
                from sc_ros.data.crops import CROP_H, CROP_W, N_SCALARS

                example = (torch.zeros(2, 6, CROP_H, CROP_W), torch.zeros(2, N_SCALARS))
                # the refiner is small: an int8 network keeps it in f32 (no calibration crops needed)
                prec = "f32" if self.engine_precision == "int8" else self.engine_precision
                runner = self._build(lambda: fold_batchnorm(refiner.cpu()).float(), example, ("crops", "scalars"),
                                     ("out",), self._key(part, CROP_W, CROP_H, prec), prec)

                def run_engine(crops: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
                    feeds = {"crops": np.ascontiguousarray(crops.float().cpu().numpy()),
                             "scalars": np.ascontiguousarray(scalars.float().cpu().numpy())}
                    return torch.from_numpy(runner.run(feeds)[0])

                return run_engine
            except Exception as e:  # noqa: BLE001 - as for the network: torch still works
                self.log(f"refiner on {self.backend}: conversion failed ({type(e).__name__}: {e}): running torch fp32")
        plan = self.plan
        fmt = torch.channels_last if plan.channels_last else torch.contiguous_format
        m = fold_batchnorm(refiner.to(plan.device)).to(memory_format=fmt)

        def run_torch(crops: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
            with torch.inference_mode(), plan.autocast():
                return m(crops.to(plan.device).contiguous(memory_format=fmt), scalars.to(plan.device)).float()

        return run_torch

    # ---- torch --------------------------------------------------------------------------------
    def _compile(self) -> None:
        try:
            import torch._inductor.config as inductor_config

            inductor_config.freezing = True
            if self.plan.dtype == torch.bfloat16:
                self.model = self.model.to(torch.bfloat16)
                self._input_dtype = torch.bfloat16
            self._run = torch.compile(self.model)
        except Exception as e:  # noqa: BLE001 - compile is an optional accelerator
            import warnings

            warnings.warn(f"torch.compile unavailable, running eager: {type(e).__name__}: {e}", stacklevel=2)
            self.model = self.model.float()
            self._run, self._input_dtype = self.model, torch.float32

    @torch.inference_mode()
    def forward(self, left: torch.Tensor, right: torch.Tensor) -> dict[str, torch.Tensor]:
        """Float (B, 3, H, W) 0..255 tensors -> ACTIVATED head maps (float32)."""
        if self.backend != "torch":
            h, w = int(left.shape[2]), int(left.shape[3])
            runner = self._engine(h, w)
            if runner is not None:
                outs = runner.run({"left": np.ascontiguousarray(left.float().cpu().numpy()),
                                   "right": np.ascontiguousarray(right.float().cpu().numpy())})
                return {n: torch.from_numpy(o) for n, o in zip(self.cfg.head_spec(), outs)}
            self._start_fallback(h, w)  # then the torch path below
        if self.plan.channels_last:
            left = left.contiguous(memory_format=torch.channels_last)
            right = right.contiguous(memory_format=torch.channels_last)
        left = left.to(self.plan.device, self._input_dtype)
        right = right.to(self.plan.device, self._input_dtype)
        if self._run is not self.model:
            try:
                if self._input_dtype == torch.bfloat16:  # compiled bf16 weights: no autocast needed
                    return activate(self._run(left, right))
                with self.plan.autocast():
                    return activate(self._run(left, right))
            except Exception as e:  # noqa: BLE001 - compile failed on first use: fall back
                import warnings

                warnings.warn(f"torch.compile failed, running eager: {type(e).__name__}: {e}", stacklevel=2)
                self.model = self.model.float()
                self._run, self._input_dtype = self.model, torch.float32
                left, right = left.float(), right.float()
        with self.plan.autocast():
            raw = self._run(left, right)
        return activate(raw)

    def _torch_model(self) -> torch.nn.Module:
        """The BatchNorm-folded network of the torch path, on the plan's device and memory format."""
        fmt = torch.channels_last if self.plan.channels_last else torch.contiguous_format
        return fold_batchnorm(self._source.to(self.plan.device)).to(memory_format=fmt)

    def _start_fallback(self, h: int, w: int) -> None:
        """An input size beyond ``max_engine_sizes`` runs the torch path (the same folded weights;
        built, and logged, on the first such frame). Each engine is compiled for one input size and
        kept, so a stream of ever new sizes (frames of many rigs) would convert and hold one engine
        per frame (gigabytes; seconds a frame)."""
        if self.model is None:
            self.log(f"input size {w}x{h}: {self.max_engine_sizes} input sizes already have {self.name} engines; "
                     f"this and any further new size run on torch {self.plan.name} "
                     "(a camera of one size needs one engine)")
            self.model = self._run = self._torch_model()
        self.fallback_frames += 1

    def predict(self, lefts, rights, center_threshold: float | None = None,
                vertex_threshold: float | None = None) -> list[Detections2D3D]:
        left = images_to_tensor(lefts if not isinstance(lefts, np.ndarray) or lefts.ndim == 4 else [lefts])
        right = images_to_tensor(rights if not isinstance(rights, np.ndarray) or rights.ndim == 4 else [rights])
        out = self.forward(left, right)
        return decode(out, self.cfg, center_threshold=center_threshold, vertex_threshold=vertex_threshold)


def fold_batchnorm(model: torch.nn.Module) -> torch.nn.Module:
    """An inference copy of ``model`` with every BatchNorm folded into the conv before it.

    Eval-mode BN is an affine map per channel, so ``bn(conv(x)) = conv'(x)`` with scaled
    weights and a bias; this removes one full pass over each activation map. Pairs found:
    ``convN``/``bnN`` and ``conv``/``bn`` attributes of one module, ``Sequential`` runs
    ``[Conv2d, BatchNorm2d, ...]``, and the DCN block's ``conv``/``actf[0]``. The original
    model is left untouched (its state dict stays loadable).
    """
    import copy

    from torch import nn
    from torch.nn.utils.fusion import fuse_conv_bn_weights

    from .dcn import ModulatedDeformConv2d

    m = copy.deepcopy(model).eval()

    def fold(conv, bn) -> bool:
        if not isinstance(bn, nn.BatchNorm2d) or not isinstance(conv, (nn.Conv2d, ModulatedDeformConv2d)):
            return False
        if isinstance(conv, nn.Conv2d) and conv.groups != 1 and conv.groups != conv.out_channels:
            return False
        w, b = fuse_conv_bn_weights(conv.weight, conv.bias, bn.running_mean, bn.running_var, bn.eps,
                                    bn.weight, bn.bias)
        conv.weight = nn.Parameter(w.detach(), requires_grad=False)
        conv.bias = nn.Parameter(b.detach(), requires_grad=False)
        return True

    for mod in list(m.modules()):
        if isinstance(mod, nn.Sequential):
            for i in range(len(mod) - 1):
                if fold(mod[i], mod[i + 1]):
                    mod[i + 1] = nn.Identity()
            continue
        names = dict(mod.named_children())
        for cname, child in names.items():
            if not isinstance(child, (nn.Conv2d, ModulatedDeformConv2d)):
                continue
            bname = "bn" + cname[4:] if cname.startswith("conv") else None
            if bname in names and fold(child, names[bname]):
                setattr(mod, bname, nn.Identity())
            elif cname == "conv" and isinstance(names.get("actf"), nn.Sequential) and fold(child, names["actf"][0]):
                names["actf"][0] = nn.Identity()
    return m
