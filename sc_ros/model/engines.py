"""Inference engines behind :class:`~sc_ros.model.infer.Predictor`: which one runs, the on-disk
conversion cache, and the runners.

Backends (``BACKENDS``):

- ``torch``: eager PyTorch (bf16 autocast + channels_last where the CPU has bf16 units).
- ``openvino``: OpenVINO CPU plugin on the IR converted from the network's ONNX graph;
  inference precision bf16 only where the CPU has AMX-BF16/AVX512-BF16
  (:func:`~sc_ros.model.infer.cpu_has_fast_bf16`), else f32 (OpenVINO reports
  ``OPTIMIZATION_CAPABILITIES`` FP32/INT8 only on an AVX2 CPU).
- ``onnxruntime``: ONNX Runtime, fp32; on ``device`` cuda[:N] its TensorRT and CUDA execution
  providers where that onnxruntime build has them (CPU provider otherwise and always last).

``auto`` (the product default) resolves by this rule (measured, README.md "Inference
backends"):

1. ``SC_ROS_BACKEND`` in the environment, if set (pins a deployment; the test suite pins torch
   for tests that are not about engines);
2. device cuda: ``torch`` (bf16 autocast on the GPU);
3. CPU, ``openvino`` installed: ``openvino`` (fastest measured on both CPU kinds: 0.96 of the
   bf16 matmul rate on AMX Xeons; on this AVX2 EPYC about 2x torch fp32 eager);
4. CPU without fast bf16, ``onnxruntime`` installed: ``onnxruntime`` (fp32 faster than torch's
   fp32 eager here);
5. else ``torch`` (on AMX CPUs torch bf16 eager beats onnxruntime fp32: 71 vs 181 ms).

A requested engine whose package is not installed, or whose conversion fails, falls back to
torch with one log line naming the reason.

Conversion cache: an engine's artefacts (ONNX for onnxruntime, IR ``.xml`` + ``.bin`` for
OpenVINO) are written once into ``.engine_cache/`` beside the checkpoint, or the user cache
dir (``$XDG_CACHE_HOME/sc_ros/engines``, default ``~/.cache/sc_ros/engines``) where that
folder is not writable; ``SC_ROS_ENGINE_CACHE`` overrides both. The file names are the key:
checkpoint SHA-256, the part (``net`` / ``refiner``), input size, backend, precision and
``CACHE_FORMAT``; beside the checkpoint, conversions of its earlier versions (other hashes)
are removed when a new one is written. A JSON manifest holding every artefact's SHA-256 is written last (all files
go to a temporary folder first and are renamed into place), so a half-written or altered
artefact fails verification and is rebuilt, never loaded.
"""

from __future__ import annotations

import glob
import hashlib
import importlib
import json
import os
import re
import shutil
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

BACKENDS = ("auto", "torch", "openvino", "onnxruntime")
PRECISIONS = ("auto", "fp32", "bf16", "int8")  # sc_ros.model.infer: select_precision, engine_precision
ENGINES = ("openvino", "onnxruntime")
CACHE_FORMAT = 1
PIP_NAMES = {"openvino": "openvino==2026.4.1", "onnxruntime": "onnxruntime==1.32.0"}

Log = Callable[[str], None]


def stderr_log(msg: str) -> None:
    """The default log sink: one line on stderr."""
    print(f"sc_ros: {msg}", file=sys.stderr, flush=True)


def engine_installed(name: str) -> bool:
    """True when the engine's Python package imports here."""
    try:
        importlib.import_module(name)
    except ImportError:
        return False
    return True


def choose_backend(backend: str = "auto", device: str = "cpu") -> tuple[str, str]:
    """``(backend actually used, one-line reason)`` for a requested ``backend`` (module doc rule)."""
    from .infer import cpu_has_fast_bf16

    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    cuda = str(device).startswith("cuda")
    if backend == "auto":
        env = os.environ.get("SC_ROS_BACKEND", "").strip()
        if env:
            if env not in BACKENDS:
                raise ValueError(f"SC_ROS_BACKEND must be one of {', '.join(BACKENDS)}, got {env!r}")
            if env != "auto":
                name, why = choose_backend(env, device)
                return name, f"SC_ROS_BACKEND={env}: {why}"
        if cuda:
            return "torch", "auto on a CUDA device: torch"
        if engine_installed("openvino"):
            return "openvino", "auto on CPU: openvino is installed (fastest measured engine on CPU)"
        if not cpu_has_fast_bf16() and engine_installed("onnxruntime"):
            return "onnxruntime", ("auto on a CPU without bf16 units: onnxruntime fp32 (faster than torch fp32; "
                                   "openvino not installed)")
        return "torch", "auto: torch (no faster engine installed for this CPU)"
    if backend == "torch":
        return "torch", "torch requested"
    if backend == "openvino" and cuda:
        return "torch", f"backend openvino runs on CPU only, device {device}: running torch"
    if not engine_installed(backend):
        return "torch", (f"backend {backend} requested but the {backend!r} package is not installed "
                         f"(pip install {PIP_NAMES[backend]}): running torch")
    return backend, f"{backend} requested"


# ---- cache -----------------------------------------------------------------------------------
def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def state_sha256(module) -> str:
    """Hash of a module's state dict (names, shapes and bytes): the key of a model without a file."""
    h = hashlib.sha256()
    for k, v in module.state_dict().items():
        t = v.detach().cpu().contiguous()
        h.update(k.encode())
        h.update(f"{tuple(t.shape)}{t.dtype}".encode())
        h.update((t.float() if t.is_floating_point() else t).numpy().tobytes())
    return h.hexdigest()


def _writable_dir(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=d, prefix=".probe"):
            pass
        return True
    except OSError:
        return False


def user_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sc_ros" / "engines"


def cache_dir_for(checkpoint: str | os.PathLike | None) -> Path:
    """Where a checkpoint's engine artefacts go (module doc); created."""
    env = os.environ.get("SC_ROS_ENGINE_CACHE")
    if env:
        d = Path(env)
        d.mkdir(parents=True, exist_ok=True)
        return d
    if checkpoint is not None:
        d = Path(checkpoint).resolve().parent / ".engine_cache"
        if _writable_dir(d):
            return d
    d = user_cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    return d


def prune_stale(cache_dir: Path, stem: str, sha: str) -> list[Path]:
    """Remove the artefacts of earlier versions of checkpoint ``stem`` (other hashes) from the
    folder beside it: a retrained checkpoint leaves no dead conversions. Returns what went."""
    pat = re.compile(rf"^{re.escape(stem)}-([0-9a-f]{{16}})-")
    gone = []
    for p in cache_dir.iterdir():
        m = pat.match(p.name)
        if m and m.group(1) != sha[:16] and p.is_file():
            p.unlink(missing_ok=True)
            gone.append(p)
    return gone


def prune_sizes(cache_dir: Path, prefix: str, keep: int) -> list[Path]:
    """Keep the ``keep`` newest cached conversions whose key starts with ``prefix`` (one checkpoint's
    network at its input sizes; manifests by modification time) and remove the others' files: a
    detector fed frames of many sizes would otherwise fill the disk (about 17 MB a size)."""
    manifests = sorted((p for p in cache_dir.glob(f"{glob.escape(prefix)}*.json") if p.is_file()),
                       key=lambda p: p.stat().st_mtime, reverse=True)
    gone = []
    for m in manifests[keep:]:
        try:
            names = list(json.loads(m.read_text()).get("files", {}))
        except (OSError, ValueError, AttributeError):
            names = []
        for p in [*(cache_dir / n for n in names), m]:
            if p.is_file():
                p.unlink(missing_ok=True)
                gone.append(p)
    return gone


def _verified(manifest: Path) -> list[Path] | None:
    """The artefact paths if the manifest parses, has our format and every file's hash matches."""
    try:
        doc = json.loads(manifest.read_text())
        if doc.get("format") != CACHE_FORMAT:
            return None
        files = [manifest.parent / n for n in doc["files"]]
        if all(p.is_file() and file_sha256(p) == doc["files"][p.name] for p in files):
            return files
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass
    return None


def cached_artefacts(cache_dir: Path, key: str, build: Callable[[Path], Sequence[Path]],
                     log: Log = stderr_log, rebuild: bool = False) -> tuple[list[Path], bool]:
    """``(files, reused)``: the verified artefacts of ``key`` in ``cache_dir``, built with
    ``build(tmpdir) -> files`` when absent, unverifiable (corrupt) or ``rebuild``; atomic."""
    manifest = cache_dir / f"{key}.json"
    if not rebuild and manifest.exists():
        files = _verified(manifest)
        if files is not None:
            return files, True
        log(f"engine cache {manifest.name}: corrupt or incomplete, rebuilding")
    tmp = Path(tempfile.mkdtemp(dir=cache_dir, prefix=f".{key}."))
    try:
        built = [Path(p) for p in build(tmp)]
        entries = {p.name: file_sha256(p) for p in built}
        for p in built:
            os.replace(p, cache_dir / p.name)
        mtmp = tmp / manifest.name
        mtmp.write_text(json.dumps({"format": CACHE_FORMAT, "key": key, "files": entries}, indent=1))
        os.replace(mtmp, manifest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return [cache_dir / p.name for p in built], False


# ---- runners ---------------------------------------------------------------------------------
class OrtRunner:
    """An onnxruntime session: ``run(feeds) -> [outputs]`` (numpy float32, in ``output_names`` order)."""

    def __init__(self, onnx_path: Path, output_names: Sequence[str], device: str = "cpu", threads: int = 0,
                 log: Log = stderr_log) -> None:
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        if threads:
            so.intra_op_num_threads = threads
        providers = ["CPUExecutionProvider"]
        if str(device).startswith("cuda"):
            have = ort.get_available_providers()
            idx = int(str(device).split(":")[1]) if ":" in str(device) else 0
            gpu = [(p, {"device_id": idx}) for p in ("TensorrtExecutionProvider", "CUDAExecutionProvider") if p in have]
            if not gpu:
                log(f"onnxruntime: this build has no CUDA/TensorRT provider (has {', '.join(have)}): running on CPU")
            providers = [*gpu, "CPUExecutionProvider"]
        self.session = ort.InferenceSession(str(onnx_path), so, providers=providers)
        self.providers = self.session.get_providers()
        self.output_names = list(output_names)

    def run(self, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        return self.session.run(self.output_names, feeds)


class OvRunner:
    """An OpenVINO CPU compiled model: ``run(feeds) -> [outputs]`` (copies, ``output_names`` order)."""

    def __init__(self, xml_path: Path, output_names: Sequence[str], precision: str = "f32", threads: int = 0) -> None:
        import openvino as ov

        # an int8 IR holds its own quantised ops; the rest of its graph runs in f32
        cfg = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_PRECISION_HINT": "f32" if precision == "int8" else precision}
        if threads:
            cfg["INFERENCE_NUM_THREADS"] = threads
        self.compiled = ov.Core().compile_model(str(xml_path), "CPU", cfg)
        self.request = self.compiled.create_infer_request()
        self.outputs = [self.compiled.output(n) for n in output_names]
        self.precision = precision
        self._lock = threading.Lock()  # one infer request: calls from several threads take turns

    def run(self, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        with self._lock:
            self.request.infer(feeds)
            return [np.array(self.request.get_tensor(o).data, copy=True) for o in self.outputs]


def build_engine(backend: str, precision: str, module: Callable, inputs: Sequence, input_names: Sequence[str],
                 output_names: Sequence[str], cache_dir: Path, key: str, device: str = "cpu",
                 threads: int = 0, log: Log = stderr_log):
    """Convert the module ``module()`` makes (called on a cache miss only; cached under ``key``)
    and load it: ``(runner, reused_cache)``. OpenVINO ``precision`` int8: the f32 IR is quantised
    (:func:`sc_ros.model.quantize.int8_ir`).

    A cached artefact that verifies but does not load (e.g. written by another engine version)
    is rebuilt once."""
    from .export import onnx_to_openvino, write_onnx

    def build(tmp: Path) -> list[Path]:
        onnx_path = write_onnx(module(), inputs, input_names, output_names, tmp / f"{key}.onnx")
        if backend == "onnxruntime":
            return [onnx_path]
        if precision == "int8":
            from .quantize import int8_ir

            f32 = onnx_to_openvino(onnx_path, tmp / "f32" / f"{key}.xml")
            xml = int8_ir(f32, tmp / f"{key}.xml", int(inputs[0].shape[3]), int(inputs[0].shape[2]))
            shutil.rmtree(tmp / "f32")
        else:
            xml = onnx_to_openvino(onnx_path, tmp / f"{key}.xml")
        return [xml.with_suffix(".bin"), xml]

    def load(files: list[Path]):
        main = next(p for p in files if p.suffix in (".onnx", ".xml"))
        if backend == "onnxruntime":
            return OrtRunner(main, output_names, device, threads, log)
        return OvRunner(main, output_names, precision, threads)

    files, reused = cached_artefacts(cache_dir, key, build, log)
    try:
        return load(files), reused
    except Exception as e:  # noqa: BLE001 - a verified file the engine rejects: convert again
        if not reused:
            raise
        log(f"engine cache {key}: {backend} could not load it ({type(e).__name__}: {e}); rebuilding")
        files, _ = cached_artefacts(cache_dir, key, build, log, rebuild=True)
        return load(files), False
