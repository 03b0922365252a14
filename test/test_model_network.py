"""Network shapes, stereo gradient reachability, strict checkpoint/pretrained loading."""

import numpy as np
import pytest
import torch

from sc_ros.model.checkpoint import CheckpointError, load_model, read_checkpoint, save_checkpoint
from sc_ros.model.config import ConfigError, ModelConfig
from sc_ros.model.heads import activate
from sc_ros.model.infer import Predictor, fold_batchnorm, select_precision
from sc_ros.model.network import StereoCenterNet, images_to_tensor
from sc_ros.model.resnet import PretrainedError, ResNet18

torch.set_num_threads(2)
W, H = 128, 64


def _inputs(seed=0, b=1):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 3, H, W, generator=g) * 255, torch.rand(b, 3, H, W, generator=g) * 255


@pytest.mark.parametrize("backbone", ["resnet18", "dla34"])
def test_output_shapes(backbone):
    cfg = ModelConfig(backbone=backbone, input_width=W, input_height=H, class_names=("Car", "Pedestrian", "Cyclist"))
    torch.manual_seed(0)
    model = StereoCenterNet(cfg).eval()
    left, right = _inputs(b=2)
    with torch.no_grad():
        out = model(left, right)
        feat = model.features(left, right)
    assert feat.shape == (2, cfg.backbone_channels, H // 4, W // 4)
    assert feat.shape[1] == (128 if backbone == "resnet18" else 256)
    expect = {"hm": 3, "reg": 2, "wh": 2, "lr": 2, "wr": 1, "rot": 8, "dim": 3, "vhm": 4, "vreg": 2, "c2v": 8}
    assert {k: v.shape for k, v in out.items()} == {k: (2, c, H // 4, W // 4) for k, c in expect.items()}
    act = activate(out)
    assert torch.all((act["hm"] > 0) & (act["hm"] < 1)) and torch.all(act["wr"] > 0)
    # Heatmap bias starts at a 0.1 prior.
    assert abs(float(model.heads.out["hm"].bias[0].detach()) - (-np.log(9))) < 1e-6


def test_ablation_heads():
    cfg = ModelConfig(input_width=W, input_height=H, keypoints="none", right_heads=True)
    model = StereoCenterNet(cfg).eval()
    with torch.no_grad():
        out = model(*_inputs())
    assert set(out) == {"hm", "reg", "wh", "lr", "wr", "rot", "dim", "depth", "hm_r", "reg_r"}
    cfg1 = ModelConfig(input_width=W, input_height=H, keypoints="one")
    assert cfg1.head_spec()["vhm"] == 1 and cfg1.head_spec()["c2v"] == 2


def test_right_image_reaches_stereo_heads_and_left_reaches_all():
    """Eval mode: the L-R distance and right width depend on the right image (they would
    not in a "stereo" model whose right branch is disconnected)."""
    torch.manual_seed(1)
    model = StereoCenterNet(ModelConfig(input_width=W, input_height=H)).eval()
    left, right = _inputs(2)
    right2 = right.clone()
    right2[..., 16:48, 40:90] = 255 - right2[..., 16:48, 40:90]
    left2 = left.clone()
    left2[..., 16:48, 40:90] = 255 - left2[..., 16:48, 40:90]
    with torch.no_grad():
        base = model(left, right)
        r_changed = model(left, right2)
        l_changed = model(left2, right)
    for name in ("lr", "wr"):
        d = (r_changed[name] - base[name]).abs().max() / base[name].abs().max()
        assert d > 1e-3, name
    for name in base:
        d = (l_changed[name] - base[name]).abs().max() / base[name].abs().max()
        assert d > 1e-3, name
    # Gradient path: d(lr, wr at one cell) / d(right image) is non-zero near that cell.
    r = right.clone().requires_grad_(True)
    out = model(left, r)
    (out["lr"][0, :, 8, 16].sum() + out["wr"][0, 0, 8, 16]).backward()
    g = r.grad.abs().sum(dim=(0, 1))
    assert g[16:48, 40:90].sum() > 0
    assert g.sum() > 0


def test_input_validation():
    model = StereoCenterNet(ModelConfig(input_width=W, input_height=H)).eval()
    with pytest.raises(ValueError, match="multiple of 32"):
        model(torch.zeros(1, 3, 60, 128), torch.zeros(1, 3, 60, 128))
    with pytest.raises(ValueError, match="differ"):
        model(torch.zeros(1, 3, 64, 128), torch.zeros(1, 3, 64, 96))
    with pytest.raises(ConfigError, match="input_width"):
        ModelConfig(input_width=100)
    with pytest.raises(ConfigError, match="class_priors"):
        ModelConfig(class_names=("Spaceship",))
    with pytest.raises(ConfigError, match="class_thresholds: 'Cyclist' is not one of"):
        ModelConfig(class_names=("Car",), class_thresholds={"Cyclist": 0.1})
    with pytest.raises(ConfigError, match="class_thresholds: 'Car' needs a score"):
        ModelConfig(class_thresholds={"Car": 1.5})
    cfg = ModelConfig(class_names=("Car", "Pedestrian"), class_thresholds={"Pedestrian": 0.15})
    assert ModelConfig.from_dict(cfg.to_dict()).class_thresholds == {"Pedestrian": 0.15}
    with pytest.raises(ValueError, match="uint8"):
        images_to_tensor(np.zeros((64, 128, 3), np.float32))


def test_checkpoint_roundtrip_and_strict_rejection(tmp_path):
    cfg = ModelConfig(input_width=W, input_height=H, class_names=("Car", "Cyclist"),
                      class_priors={"Car": (4.0, 1.7, 1.5)})
    torch.manual_seed(2)
    model = StereoCenterNet(cfg).eval()
    path = save_checkpoint(tmp_path / "a.pt", model, cfg, step=7, train_config={"x": 1})
    loaded, meta = load_model(path)
    assert meta["class_names"] == ("Car", "Cyclist")
    assert meta["class_priors"]["Car"] == (4.0, 1.7, 1.5) and meta["step"] == 7
    assert meta["config"] == cfg and meta["revision"]
    left, right = _inputs(3)
    with torch.no_grad():
        a, b = model(left, right), loaded(left, right)
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=0, rtol=0)

    ck = read_checkpoint(path)
    ck["model"].pop("heads.out.hm.bias")
    ck["model"]["heads.out.extra.weight"] = torch.zeros(1)
    torch.save(ck, tmp_path / "b.pt")
    with pytest.raises(CheckpointError) as e:
        load_model(tmp_path / "b.pt")
    assert "heads.out.hm.bias" in str(e.value) and "heads.out.extra.weight" in str(e.value)

    # A config that does not fit the weights (another keypoint mode) is rejected too.
    ck = read_checkpoint(path)
    ck["model_config"]["keypoints"] = "none"
    torch.save(ck, tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match="heads.out.depth"):
        load_model(tmp_path / "c.pt")
    torch.save({"weights": 1}, tmp_path / "d.pt")
    with pytest.raises(CheckpointError, match="not a Stereo CenterNet checkpoint"):
        load_model(tmp_path / "d.pt")


def test_pretrained_trunk_loads_strictly(tmp_path):
    torch.manual_seed(3)
    src = ResNet18()
    state = dict(src.state_dict())
    state["fc.weight"] = torch.zeros(1000, 512)
    state["fc.bias"] = torch.zeros(1000)
    torch.save(state, tmp_path / "resnet18.pth")
    model = StereoCenterNet(ModelConfig(input_width=W, input_height=H))
    model.load_pretrained(str(tmp_path / "resnet18.pth"))
    torch.testing.assert_close(model.backbone.trunk.layer3[1].conv2.weight, src.layer3[1].conv2.weight)
    # torchvision names: these keys must exist for a torchvision file to load.
    assert {"conv1.weight", "bn1.running_mean", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
            "layer4.1.bn2.bias"} <= set(src.state_dict())
    bad = dict(state)
    bad.pop("layer2.0.downsample.1.running_var")
    bad["layer5.0.conv1.weight"] = torch.zeros(1)
    torch.save(bad, tmp_path / "bad.pth")
    with pytest.raises(PretrainedError) as e:
        model.load_pretrained(str(tmp_path / "bad.pth"))
    assert "layer2.0.downsample.1.running_var" in str(e.value) and "layer5.0.conv1.weight" in str(e.value)


def test_predictor_fp32_is_exact_and_plan_selection():
    torch.manual_seed(4)
    cfg = ModelConfig(input_width=W, input_height=H)
    model = StereoCenterNet(cfg).eval()
    left, right = _inputs(5)
    with torch.no_grad():
        want = activate(model(left, right))
    pred = Predictor(model, cfg, precision="fp32")
    assert pred.plan.dtype is None
    got = pred.forward(left, right)
    for k in want:  # BatchNorm is folded into the convs: equal up to float rounding
        torch.testing.assert_close(got[k], want[k], atol=1e-5, rtol=1e-5)
    l8 = left[0].permute(1, 2, 0).numpy().astype(np.uint8)
    r8 = right[0].permute(1, 2, 0).numpy().astype(np.uint8)
    dets = pred.predict(l8, r8, center_threshold=0.0)
    assert len(dets) == 1 and len(dets[0]) == cfg.max_objects and dets[0].vertices.shape[1:] == (4, 2)
    assert select_precision("bf16").dtype == torch.bfloat16
    assert select_precision("fp32").dtype is None
    with pytest.raises(ValueError, match="precision"):
        select_precision("fp16")


@pytest.mark.parametrize("backbone", ["resnet18", "dla34"])
def test_batchnorm_folding_is_exact(backbone):
    torch.manual_seed(6)
    model = StereoCenterNet(ModelConfig(backbone=backbone, input_width=W, input_height=H))
    model.train()
    with torch.no_grad():  # non-trivial running statistics
        for s in range(3):
            model(*_inputs(10 + s, b=2))
    model.eval()
    folded = fold_batchnorm(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # original untouched
    left, right = _inputs(20)
    with torch.no_grad():
        a, b = model(left, right), folded(left, right)
    for k in a:
        torch.testing.assert_close(b[k], a[k], atol=1e-5, rtol=1e-4)
