"""Inference backends (sc_ros.model.engines via the Predictor): parity with torch fp32, the
conversion cache, the auto rule and the fallback when an engine package is missing.

Tolerances: head outputs within ``REL_TOL`` (1e-3) of each head's own output scale (the export
check's rule); detections of the shipped model: same count and classes, scores within
``REL_TOL`` (a score is a probability: the heatmap head's scale is 1), boxes within 0.05 px,
locations within 0.01 m, dims within 1e-3 m, yaw within 1e-3 rad (measured on AVX2 hosts: 2e-7,
5e-3 px, 6e-4 m, 4e-5 m, 3e-6 rad; on an AVX-512 host without AMX a 0.03 pedestrian's score
differed by 1.2e-4 for OpenVINO and ONNX Runtime alike, 2026-12-25).
"""

import sys

import numpy as np
import pytest
import torch

from sc_ros.data.crops import CROP_H, CROP_W, N_SCALARS
from sc_ros.model import engines
from sc_ros.model.checkpoint import load_model, save_checkpoint
from sc_ros.model.config import ModelConfig
from sc_ros.model.export import REL_TOL
from sc_ros.model.infer import Predictor, cpu_has_fast_bf16
from sc_ros.model.network import StereoCenterNet, images_to_tensor
from sc_ros.model.refiner import DimsRefiner, RefinerConfig

torch.set_num_threads(2)
W, H = 128, 64
ENGINE_BACKENDS = ("openvino", "onnxruntime")


def _small_checkpoint(path, seed: int = 0):
    """A random ResNet-18 at 128x64 with a random (non-zero output) box refiner."""
    torch.manual_seed(seed)
    cfg = ModelConfig(input_width=W, input_height=H)
    ref = DimsRefiner(RefinerConfig(apply=("h", "w", "l"), boxes=True))
    torch.nn.init.normal_(ref.fc[-1].weight, std=0.01)
    extra = {"dims_refiner": {"config": ref.cfg.to_dict(), "state": ref.state_dict(), "trained": {}}}
    return save_checkpoint(path, StereoCenterNet(cfg), cfg, extra=extra)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return _small_checkpoint(tmp_path_factory.mktemp("engines") / "small.pt")


class Lines(list):
    def __call__(self, msg: str) -> None:
        self.append(msg)


def _pair(seed: int = 1, b: int = 1):
    g = np.random.default_rng(seed)
    return (images_to_tensor(list(g.integers(0, 256, (b, H, W, 3), dtype=np.uint8))),
            images_to_tensor(list(g.integers(0, 256, (b, H, W, 3), dtype=np.uint8))))


def _rel(got: torch.Tensor, want: torch.Tensor) -> float:
    return float((got - want).abs().max() / want.abs().max().clamp(min=1e-12))


@pytest.mark.parametrize("backend", ENGINE_BACKENDS)
def test_head_and_refiner_outputs_match_torch_fp32(small, backend):
    model, meta = load_model(small)
    ref = Predictor(model, meta["config"], precision="fp32", backend="torch")
    log = Lines()
    eng = Predictor(model, meta["config"], precision="fp32", backend=backend, checkpoint=small, log=log)
    assert eng.backend == backend and eng.name == f"{backend} f32"
    assert len(log) == 1 and backend in log[0]
    left, right = _pair(b=2)  # batch 2: the graph's batch axis is dynamic
    want, got = ref.forward(left, right), eng.forward(left, right)
    assert set(got) == set(want)
    for name in want:
        assert got[name].shape == want[name].shape and got[name].dtype == torch.float32
        assert _rel(got[name], want[name]) <= REL_TOL, name
    # the refiner runs on the same backend, any batch size
    g = torch.Generator().manual_seed(3)
    crops = torch.rand(5, 6, CROP_H, CROP_W, generator=g) * 2 - 1
    scalars = torch.randn(5, N_SCALARS, generator=g)
    r_want = ref.refiner_runner(meta["dims_refiner"])(crops, scalars)
    r_got = eng.refiner_runner(meta["dims_refiner"])(crops, scalars)
    assert r_got.shape == r_want.shape == (5, 9)
    assert _rel(r_got, r_want) <= REL_TOL


@pytest.fixture(scope="module")
def shipped_frames():
    from sc_ros.data.synth import SynthStereoSource

    src = SynthStereoSource(seed=11, n_frames=2)
    return [src[i] for i in range(2)]


@pytest.mark.parametrize("backend", ENGINE_BACKENDS)
def test_shipped_model_gives_the_same_detections(shipped_frames, backend):
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    want_det = StereoDetector(default_model_path(), precision="fp32", backend="torch")
    got_det = StereoDetector(default_model_path(), precision="fp32", backend=backend)
    assert got_det.predictor.backend == backend
    n = 0
    for f in shipped_frames:
        want = want_det.detect(f.left, f.right, f.camera)
        got = got_det.detect(f.left, f.right, f.camera)
        assert [o.cls for o in got] == [o.cls for o in want]
        for a, b in zip(got, want):
            assert abs(a.score - b.score) <= REL_TOL
            np.testing.assert_allclose(a.box_left, b.box_left, atol=0.05)
            np.testing.assert_allclose(a.box_right, b.box_right, atol=0.05)
            np.testing.assert_allclose(a.location, b.location, atol=0.01)
            np.testing.assert_allclose(a.dims, b.dims, atol=1e-3)
            assert abs(a.rotation_y - b.rotation_y) <= 1e-3
            assert (a.occluded, a.refined) == (b.occluded, b.refined)
        n += len(want)
    assert n > 0


def _cache_files(d, suffix):
    return sorted(p for p in (d / ".engine_cache").glob(f"*{suffix}"))


@pytest.mark.parametrize("backend", ENGINE_BACKENDS)
def test_conversion_cache_reused_invalidated_and_rebuilt_when_corrupt(tmp_path, monkeypatch, backend):
    monkeypatch.delenv("SC_ROS_ENGINE_CACHE", raising=False)
    ckpt = _small_checkpoint(tmp_path / "m.pt")
    left, right = _pair()

    def predictor():
        model, meta = load_model(ckpt)
        log = Lines()
        p = Predictor(model, meta["config"], precision="fp32", backend=backend, checkpoint=ckpt, log=log)
        return p, log

    first, _ = predictor()
    assert first.cache_reused is False
    want = first.forward(left, right)
    art = ".onnx" if backend == "onnxruntime" else ".bin"
    files = _cache_files(tmp_path, art)
    assert len(files) == 1 and "-net-128x64-" in files[0].name and backend in files[0].name
    mtime = files[0].stat().st_mtime_ns
    # a restart reuses the conversion
    again, _ = predictor()
    assert again.cache_reused is True and files[0].stat().st_mtime_ns == mtime
    # a corrupt artefact is rebuilt, not trusted
    raw = bytearray(files[0].read_bytes())
    raw[len(raw) // 2: len(raw) // 2 + 64] = b"\xff" * 64
    files[0].write_bytes(bytes(raw))
    fixed, log = predictor()
    assert fixed.cache_reused is False and any("corrupt" in m for m in log)
    for k, v in fixed.forward(left, right).items():
        torch.testing.assert_close(v, want[k])
    # a corrupt manifest too
    manifest = files[0].with_suffix(".json")
    manifest.write_text("{not json")
    fixed2, log = predictor()
    assert fixed2.cache_reused is False and any("corrupt" in m for m in log)
    # a changed checkpoint is a new key: converted again, its own outputs
    _small_checkpoint(ckpt, seed=1)
    changed, _ = predictor()
    assert changed.cache_reused is False
    now = _cache_files(tmp_path, art)
    assert len(now) == 1 and now[0].name != files[0].name  # the old version's conversion is gone
    model, meta = load_model(ckpt)
    ref = Predictor(model, meta["config"], precision="fp32", backend="torch").forward(left, right)
    got = changed.forward(left, right)
    assert all(_rel(got[k], ref[k]) <= REL_TOL for k in ref)
    assert not list((tmp_path / ".engine_cache").glob(".*"))  # no temporary folders left behind


def test_cache_dir_override_and_model_without_file(tmp_path, monkeypatch):
    monkeypatch.setenv("SC_ROS_ENGINE_CACHE", str(tmp_path / "cache"))
    torch.manual_seed(0)
    cfg = ModelConfig(input_width=W, input_height=H)
    p = Predictor(StereoCenterNet(cfg), cfg, precision="fp32", backend="onnxruntime", log=Lines())
    assert p.backend == "onnxruntime"
    names = [f.name for f in (tmp_path / "cache").glob("*.onnx")]
    assert len(names) == 1 and names[0].startswith("model-")  # keyed by the state dict's hash


@pytest.mark.parametrize("missing", ENGINE_BACKENDS)
def test_missing_engine_falls_back_to_torch_with_one_log_line(small, monkeypatch, missing):
    monkeypatch.setitem(sys.modules, missing, None)  # what an absent package looks like to import
    model, meta = load_model(small)
    log = Lines()
    p = Predictor(model, meta["config"], precision="fp32", backend=missing, checkpoint=small, log=log)
    assert p.backend == "torch"
    assert len(log) == 1 and "not installed" in log[0] and f"pip install {missing}" in log[0]
    left, right = _pair()
    assert set(p.forward(left, right)) == set(meta["config"].head_spec())


def test_auto_rule(monkeypatch):
    monkeypatch.delenv("SC_ROS_BACKEND", raising=False)
    assert engines.choose_backend("auto", "cuda")[0] == "torch"
    assert engines.choose_backend("auto", "cpu")[0] == "openvino"
    monkeypatch.setitem(sys.modules, "openvino", None)
    assert engines.choose_backend("auto", "cpu")[0] == ("torch" if cpu_has_fast_bf16() else "onnxruntime")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    assert engines.choose_backend("auto", "cpu")[0] == "torch"
    monkeypatch.setenv("SC_ROS_BACKEND", "openvino")  # the pin still falls back when absent
    name, why = engines.choose_backend("auto", "cpu")
    assert name == "torch" and "SC_ROS_BACKEND=openvino" in why and "not installed" in why
    monkeypatch.setenv("SC_ROS_BACKEND", "tensorflow")
    with pytest.raises(ValueError, match="SC_ROS_BACKEND"):
        engines.choose_backend("auto", "cpu")
    with pytest.raises(ValueError, match="backend must be one of"):
        engines.choose_backend("tvm", "cpu")
    assert engines.choose_backend("openvino", "cuda:0")[0] == "torch"


def test_onnxruntime_refuses_bf16(small):
    model, meta = load_model(small)
    with pytest.raises(ValueError, match="fp32 only"):
        Predictor(model, meta["config"], precision="bf16", backend="onnxruntime", checkpoint=small, log=Lines())


def test_backend_parameter_and_options():
    from sc_ros.pipeline.params import BY_NAME, validate

    p = BY_NAME["backend"]
    assert p.read_only and p.default == "auto" and set(p.choices) == set(engines.BACKENDS)
    assert "one of" in validate("backend", "tensorrt")


def test_openvino_int8_is_cached_and_keeps_the_refiner_in_f32(tmp_path):
    """precision int8: the network is quantised once (calibrated on generator frames), cached under
    an int8 key and reused; the refiner is converted in f32; the centre heatmap, which picks the
    detections, stays within 5 % of its scale of torch fp32 (measured 1.3 % on this random model)."""
    import shutil

    ck = tmp_path / "small.pt"
    shutil.copy(_small_checkpoint(tmp_path / "src.pt"), ck)
    model, meta = load_model(ck)
    log = Lines()
    eng = Predictor(model, meta["config"], precision="int8", backend="openvino", checkpoint=ck, log=log)
    assert eng.name == "openvino int8" and eng.cache_reused is False, log
    eng.refiner_runner(meta["dims_refiner"])
    names = sorted(p.name for p in _cache_files(tmp_path, ".xml"))
    assert [n.split("-", 2)[2] for n in names] == ["net-128x64-openvino-int8-v1.xml",
                                                  "refiner-128x48-openvino-f32-v1.xml"], names
    ref = Predictor(model, meta["config"], precision="fp32", backend="torch")
    left, right = _pair()
    got, want = eng.forward(left, right), ref.forward(left, right)
    assert set(got) == set(want) and all(torch.isfinite(v).all() for v in got.values())
    assert _rel(got["hm"], want["hm"]) <= 0.05
    again = Predictor(model, meta["config"], precision="int8", backend="openvino", checkpoint=ck, log=Lines())
    assert again.cache_reused is True
    np.testing.assert_array_equal(again.forward(left, right)["hm"].numpy(), got["hm"].numpy())


def test_int8_on_another_backend_runs_fp32_and_says_so(small):
    model, meta = load_model(small)
    for backend in ("torch", "onnxruntime"):
        log = Lines()
        p = Predictor(model, meta["config"], precision="int8", backend=backend, checkpoint=small, log=log)
        assert p.name in ("torch fp32", "onnxruntime f32") and p.backend == backend
        assert len(log) == 1 and "int8 runs on openvino only" in log[0], log


def test_shipped_model_int8_finds_the_same_cars(shipped_frames):
    """The shipped model quantised to int8 finds the cars OpenVINO f32 finds (2D IoU >= 0.7, same
    class, depth within 5 % or, for far objects, 2 sigma_z = 2 z^2 0.5 px / (f b), the rig's
    stereo limit: at 60 m on the KITTI rig the alignment's cost has minima metres apart, and a
    small change of the network's boxes may pick another); on the val set it costs 0.9
    AP_3D@0.7 (README). Boxes within 20 px of the image's left or right side are left out: cut by
    the border, their alignment sees one side of the car only (on frame 0 of seed 11 the stage-10
    network reports one box over two truncated cars at 6 and 15 m, and f32 and int8 put it at 8.9
    and 10.8 m, both wrong)."""
    from sc_ros.geometry.iou import iou_2d
    from sc_ros.pipeline.detector import StereoDetector, default_model_path

    f32 = StereoDetector(default_model_path(), precision="fp32", backend="openvino")
    i8 = StereoDetector(default_model_path(), precision="int8", backend="openvino")
    assert i8.predictor.name == "openvino int8"
    n = 0
    for f in shipped_frames:
        want = [o for o in f32.detect(f.left, f.right, f.camera) if o.score >= 0.5
                and 20 <= o.box_left[0] and o.box_left[2] <= f.camera.width - 20]
        got = i8.detect(f.left, f.right, f.camera)
        for a in want:
            z = a.location[2]
            tol = max(0.05 * z, 2 * z * z * 0.5 / (f.camera.fx * f.camera.baseline))
            ok = [b for b in got if b.cls == a.cls and float(np.ravel(iou_2d(b.box_left, a.box_left))[0]) >= 0.7
                  and abs(b.location[2] - z) <= tol]
            assert ok, (a.box_left, a.location)
        n += len(want)
    assert n >= 3


def test_engines_are_kept_for_a_few_input_sizes_and_further_sizes_run_torch(tmp_path, monkeypatch):
    """Each engine is compiled for one input size: frames of ever new sizes (many rigs) would
    convert and keep one per frame (4 GB and 19 GB of memory for 600 random-rig frames). Beyond
    ``max_engine_sizes`` a size runs on torch fp32 (same outputs, one log line), and the disk keeps
    the newest ``MAX_CACHED_SIZES`` conversions of a checkpoint."""
    from sc_ros.model import infer

    monkeypatch.delenv("SC_ROS_ENGINE_CACHE", raising=False)
    monkeypatch.setattr(infer, "MAX_CACHED_SIZES", 2)
    ckpt = _small_checkpoint(tmp_path / "m.pt")
    model, meta = load_model(ckpt)
    log = Lines()
    p = Predictor(model, meta["config"], precision="fp32", backend="openvino", checkpoint=ckpt, log=log,
                  max_engine_sizes=2)
    ref = Predictor(model, meta["config"], precision="fp32", backend="torch")
    g = np.random.default_rng(5)
    for h, w in ((64, 128), (64, 160), (96, 128), (64, 192), (64, 160)):
        left = images_to_tensor([g.integers(0, 256, (h, w, 3), dtype=np.uint8)])
        right = images_to_tensor([g.integers(0, 256, (h, w, 3), dtype=np.uint8)])
        got, want = p.forward(left, right), ref.forward(left, right)
        assert all(_rel(got[k], want[k]) <= REL_TOL for k in want), (h, w)
    assert sorted(p._engines) == [(64, 128), (64, 160)]      # the first two sizes; (64, 160) again: its engine
    assert p.fallback_frames == 2 and p.backend == "openvino"
    assert sum("run on torch fp32" in m for m in log) == 1 and "96x128" not in " ".join(log)
    assert any("128x96" in m for m in log)
    assert len(_cache_files(tmp_path, ".bin")) == 2
    # a third size through another predictor of the same checkpoint: the oldest conversion goes
    q = Predictor(model, meta["config"], precision="fp32", backend="openvino", checkpoint=ckpt, log=Lines())
    q.forward(*(images_to_tensor([g.integers(0, 256, (64, 224, 3), dtype=np.uint8)]) for _ in range(2)))
    names = sorted(f.name for f in _cache_files(tmp_path, ".bin"))
    assert len(names) == 2 and any("-net-224x64-" in n for n in names) and not any("-net-128x64-" in n for n in names)
    assert len(list((tmp_path / ".engine_cache").glob("*.json"))) == 2
    with pytest.raises(ValueError, match="max_engine_sizes"):
        Predictor(model, meta["config"], backend="openvino", checkpoint=ckpt, max_engine_sizes=0)
