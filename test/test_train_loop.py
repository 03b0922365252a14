"""Training loop: overfit a few frames, exact resume, DDP init (world size 1, gloo), CLI config errors."""

import copy
import socket
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import torch
from test_model_codec import make_labels

from sc_ros.geometry import box3d
from sc_ros.geometry.camera import kitti_like_camera
from sc_ros.model.checkpoint import load_model, read_checkpoint
from sc_ros.model.config import ModelConfig
from sc_ros.train import loop as train

torch.set_num_threads(2)


class BoxSource:
    """Frames of 1-3 cars drawn as flat shapes: each car's projected box in one colour and its
    projected bottom face (which shows the orientation) in another, in both views. Frame i is
    a pure function of (seed, i)."""

    def __init__(self, n, width, height, seed=0):
        self.n, self.w, self.h, self.seed = n, width, height, seed
        self.cam = kitti_like_camera(1242, 375).scaled(width / 1242, height / 375, width, height)

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        rng = np.random.default_rng([self.seed, i])
        objs = []
        for k in range(int(rng.integers(1, 4))):
            objs.append(("Car", 1.5, 1.6, 3.9, -7 + 7 * k + rng.uniform(-1, 1), 1.65, rng.uniform(10, 25),
                         rng.uniform(-np.pi, np.pi)))
        labels = make_labels(self.cam, objs)
        imgs = []
        for side in ("left", "right"):
            img = rng.integers(40, 80, (self.h, self.w, 3)).astype(np.uint8)
            for lab in sorted(labels, key=lambda lb: -lb.location[2]):
                c = box3d.corners(lab.dims[None], lab.location[None], np.array([lab.rotation_y]))
                uv = self.cam.project(c[0], side)
                hull = cv2.convexHull(uv.astype(np.float32)).astype(np.int32)
                cv2.fillConvexPoly(img, hull, (200, 60, 60))
                cv2.fillConvexPoly(img, uv[:4].astype(np.int32), (60, 200, 220))
                cv2.circle(img, tuple(int(v) for v in uv[0]), 2, (255, 255, 255), -1)  # front-left vertex
            imgs.append(img)
        return SimpleNamespace(image_id=f"{i:06d}", left=imgs[0], right=imgs[1], camera=self.cam, labels=labels)


def shift_augment(sample, rng):
    """A tiny random augmentation (vertical 0-3 px shift of both views + camera) so the
    resume test covers the per-(seed, epoch, index) augmentation RNG."""
    dy = int(rng.integers(0, 4))
    cam = sample.camera.translated(0, dy, sample.camera.width, sample.camera.height)
    out = []
    for img in (sample.left, sample.right):
        s = np.zeros_like(img)
        s[dy:] = img[: img.shape[0] - dy]
        out.append(s)
    labels = copy.deepcopy(sample.labels)
    for lab in labels:
        lab.bbox = lab.bbox + np.array([0, dy, 0, dy])
    return SimpleNamespace(image_id=sample.image_id, left=out[0], right=out[1], camera=cam, labels=labels)


def config(tmp_path, **train_kw):
    cfg = train.load_config(None, [])
    cfg["model"] = {"input_width": 256, "input_height": 96, "class_names": ["Car"]}
    cfg["train"].update({"batch_size": 2, "num_workers": 0, "precision": "fp32", "log_every": 1,
                         "checkpoint_every": 0, "epochs": 100, "seed": 3})
    cfg["train"].update(train_kw)
    cfg["out_dir"] = str(tmp_path)
    return cfg


@pytest.mark.timeout(900)  # ~25 s on an idle 2-core machine; minutes while other jobs share the cores
def test_overfit_few_frames(tmp_path):
    """The loss on 2 frames of the synthetic generator falls at least 10x within 45 CPU
    steps (fixed loss weights; about 33 steps are needed)."""
    from sc_ros.data.synth import SynthStereoSource

    cfg = config(tmp_path, lr=1e-3, loss_weighting="fixed", max_steps=45, grad_clip=10.0)
    cfg["model"].update(input_width=320, input_height=96)
    cfg["data"]["cache"] = True
    src = SynthStereoSource(seed=5, n_frames=2, width=310, height=94)
    assert sum(len([lb for lb in src[i].labels if lb.type == "Car"]) for i in range(2)) >= 4
    tr = train.Trainer(cfg, source=src, augment=train.PadOnly(ModelConfig(**cfg["model"])), quiet=True)
    losses = []
    it = iter(tr.loader())
    for _ in range(45):
        losses.append(tr.train_step(next(it))["loss"])
        if len(losses) >= 3 and np.mean(losses[-3:]) * 10 <= losses[0]:
            break
    assert np.mean(losses[-3:]) * 10 <= losses[0], losses


def test_resume_gives_the_same_next_loss(tmp_path):
    src = BoxSource(4, 128, 64)
    kw = dict(max_steps=5)
    base = config(tmp_path / "a", **kw)
    base["model"].update(input_width=128, input_height=64)
    full = train.Trainer(copy.deepcopy(base), source=src, augment=shift_augment, quiet=True).run()

    part_cfg = copy.deepcopy(base)
    part_cfg["out_dir"] = str(tmp_path / "b")
    part_cfg["train"]["max_steps"] = 3  # stops mid-epoch 1 (2 steps per epoch)
    train.Trainer(part_cfg, source=src, augment=shift_augment, quiet=True).run()
    ckpt = read_checkpoint(tmp_path / "b" / "last.pt")
    assert ckpt["step"] == 3 and ckpt["optimizer"] is not None and ckpt["rng"] is not None
    assert ckpt["train_config"]["train"]["max_steps"] == 3 and ckpt["revision"]
    resumed_cfg = copy.deepcopy(ckpt["train_config"])
    resumed_cfg["train"]["max_steps"] = 5
    resumed = train.Trainer(resumed_cfg, resume=ckpt, source=src, augment=shift_augment, quiet=True).run()
    assert resumed["loss"] == full["loss"] and resumed["raw_sum"] == full["raw_sum"]
    # The CSV log continued where it stopped.
    rows = (tmp_path / "b" / "train_log.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3", "4", "5"]
    model, meta = load_model(tmp_path / "b" / "last.pt")
    assert meta["step"] == 5 and meta["class_names"] == ("Car",)


def test_init_starts_a_new_run_from_checkpoint_weights(tmp_path):
    """``train.init``: the weights of a checkpoint (here one written after 3 steps) start a
    fresh run (step 0, new optimizer); another class list is adapted by class name (the per-class
    heatmap channels; new classes start from the first old class), a checkpoint of another
    network is refused by name."""
    from sc_ros.model.checkpoint import CheckpointError

    src = BoxSource(4, 128, 64)
    base = config(tmp_path / "a", max_steps=3)
    base["model"].update(input_width=128, input_height=64)
    train.Trainer(copy.deepcopy(base), source=src, augment=shift_augment, quiet=True).run()
    ckpt = read_checkpoint(tmp_path / "a" / "last.pt")
    init_cfg = copy.deepcopy(base)
    init_cfg["out_dir"] = str(tmp_path / "b")
    init_cfg["train"]["init"] = str(tmp_path / "a" / "last.pt")
    tr = train.Trainer(init_cfg, source=src, augment=shift_augment, quiet=True)
    assert tr.step == 0 and not tr.optimizer.state
    state = tr.model.state_dict()
    assert all(torch.equal(state[k], v) for k, v in ckpt["model"].items())
    fresh = train.Trainer(copy.deepcopy(base), source=src, augment=shift_augment, quiet=True).model.state_dict()
    assert any(not torch.equal(fresh[k], v) for k, v in ckpt["model"].items())
    more = copy.deepcopy(init_cfg)
    more["model"]["class_names"] = [*base["model"].get("class_names", ["Car"]), "Cyclist"]
    grown = train.Trainer(more, source=src, augment=shift_augment, quiet=True).model.state_dict()
    w = ckpt["model"]["heads.out.hm.weight"]
    assert grown["heads.out.hm.weight"].shape[0] == w.shape[0] + 1
    assert torch.equal(grown["heads.out.hm.weight"][: w.shape[0]], w)
    assert torch.equal(grown["heads.out.hm.weight"][-1], w[0])
    assert all(torch.equal(grown[k], v) for k, v in ckpt["model"].items() if not k.startswith("heads.out.hm."))
    other = copy.deepcopy(init_cfg)
    other["model"]["keypoints"] = "none"
    with pytest.raises(CheckpointError, match="train.init"):
        train.Trainer(other, source=src, augment=shift_augment, quiet=True)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_world_size_one_gloo(tmp_path, monkeypatch):
    import torch.distributed as dist

    monkeypatch.setenv("RANK", "0")
    monkeypatch.setenv("WORLD_SIZE", "1")
    monkeypatch.setenv("LOCAL_RANK", "0")
    monkeypatch.setenv("MASTER_ADDR", "127.0.0.1")
    monkeypatch.setenv("MASTER_PORT", str(_free_port()))
    cfg = config(tmp_path, max_steps=2)
    cfg["model"].update(input_width=128, input_height=64)
    try:
        tr = train.Trainer(cfg, source=BoxSource(4, 128, 64), augment=False, quiet=True)
        assert tr.distributed and dist.get_world_size() == 1 and dist.get_backend() == "gloo"
        assert isinstance(tr.ddp, torch.nn.parallel.DistributedDataParallel)
        out = tr.run()
        assert np.isfinite(out["loss"])
        assert (tmp_path / "last.pt").is_file()
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()


def test_config_errors(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("train:\n  batch_sise: 4\n")
    with pytest.raises(train.ConfigError, match="train.batch_sise"):
        train.load_config(str(p))
    with pytest.raises(train.ConfigError, match="model"):
        train.load_config(None, ["model.kernal=radius"])
    cfg = train.load_config(None, ["train.batch_size=3", "model.kernel=radius", "data.synth.foo=1"])
    assert cfg["train"]["batch_size"] == 3 and cfg["model"]["kernel"] == "radius"
    with pytest.raises(train.ConfigError, match="expected section.key=value"):
        train.load_config(None, ["oops"])


def test_shipped_configs_load():
    from pathlib import Path

    files = sorted((Path(__file__).resolve().parents[1] / "config" / "train").glob("*.yaml"))
    assert {f.stem for f in files} >= {"r18_cpu_small", "r18_paper", "dla34_paper"}
    for f in files:
        cfg = train.load_config(str(f))
        mc = ModelConfig(**cfg["model"])
        assert mc.input_width % 32 == 0
    paper = train.load_config(str(files[0].parent / "dla34_paper.yaml"))
    assert paper["model"]["backbone"] == "dla34" and paper["train"]["batch_size"] == 8
    r18 = train.load_config(str(files[0].parent / "r18_paper.yaml"))
    assert r18["train"]["batch_size"] == 16 and r18["train"]["lr"] == 1.5e-4


def test_augmentation_is_keyed_by_seed_epoch_index():
    """The configured augmentation (data layer's flip-swap + scaling + padding) is a pure
    function of (seed, epoch, index): the basis of exact resume with any worker count."""
    from sc_ros.data.synth import SynthStereoSource
    from sc_ros.model.dataset import StereoTargetDataset

    cfg = train.load_config(None, ["model.input_width=320", "model.input_height=96", "augment.flip_swap=0.5"])
    mc = ModelConfig(**cfg["model"])
    src = SynthStereoSource(seed=2, n_frames=3, width=310, height=94)
    ds = StereoTargetDataset(src, mc, train.Augmenter(cfg["augment"], mc), seed=7)
    a, b = ds[(0, 1)], ds[(0, 1)]
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert a["left"].shape == (3, 96, 320)
    differs = [not torch.equal(ds[(e, 1)]["left"], a["left"]) for e in range(1, 6)]
    assert any(differs)
    plain = StereoTargetDataset(src, mc, train.PadOnly(mc))[(0, 1)]
    assert plain["left"].shape == (3, 96, 320) and plain["mask"].sum() >= 1
    # A flipped sample is the mirrored right image.
    flips = train.Augmenter({**cfg["augment"], "flip_swap": 1.0, "scale_prob": 0.0}, mc)
    s = flips(src[1], np.random.default_rng(0))
    np.testing.assert_array_equal(s.left[:94, :310], src[1].right[:, ::-1])


def test_dimension_loss_option(tmp_path):
    """train.dim_loss picks the dimension head's regression loss: l1 (the paper) or l2, the mean
    absolute / squared residual over the objects' cells; anything else is a config error."""
    from sc_ros.model.decode import gather
    from sc_ros.model.losses import loss_terms

    src = BoxSource(2, 128, 64)
    cfg = config(tmp_path, dim_loss="l2", loss_weighting="fixed")
    cfg["model"].update(input_width=128, input_height=64)
    tr = train.Trainer(cfg, source=src, augment=train.PadOnly(ModelConfig(**cfg["model"])), quiet=True)
    assert tr.criterion.dim_loss == "l2"
    b = tr.to_device(next(iter(tr.loader())))
    with torch.no_grad():
        raw = tr.model(b["left"], b["right"])
        e = (gather(raw["dim"].float(), b["ind"]) - b["dim"])[b["mask"] > 0]
        assert e.numel() >= 3 and float(e.abs().mean()) > 0
        l2 = float(loss_terms(raw, b, "l2")["dim"])
        l1 = float(loss_terms(raw, b, "l1")["dim"])
        assert l2 == pytest.approx(float((e * e).mean()), rel=1e-4)
        assert l1 == pytest.approx(float(e.abs().mean()), rel=1e-4)
        _, terms = tr.criterion(raw, b)
        assert float(terms["dim"]) == pytest.approx(l2, rel=1e-6)
    bad = config(tmp_path / "bad", dim_loss="huber")
    bad["model"].update(input_width=128, input_height=64)
    with pytest.raises(train.ConfigError, match="dimension loss"):
        train.Trainer(bad, source=src, augment=train.PadOnly(ModelConfig(**bad["model"])), quiet=True)


def test_max_minutes_stops_on_the_clock_and_resumes(tmp_path):
    """``train.max_minutes``: the run stops once that much time has passed (here at once after
    the first step's check), saves a resumable ``last.pt`` and no ``model.pt``."""
    src = BoxSource(4, 128, 64)
    cfg = config(tmp_path / "a", max_steps=5, max_minutes=1e-9)
    cfg["model"].update(input_width=128, input_height=64)
    train.Trainer(cfg, source=src, augment=shift_augment, quiet=True).run()
    ckpt = read_checkpoint(tmp_path / "a" / "last.pt")
    assert ckpt["step"] == 0 and not (tmp_path / "a" / "model.pt").exists()
    more = copy.deepcopy(ckpt["train_config"])
    more["train"]["max_minutes"] = 0
    train.Trainer(more, resume=ckpt, source=src, augment=shift_augment, quiet=True).run()
    assert read_checkpoint(tmp_path / "a" / "last.pt")["step"] == 5
