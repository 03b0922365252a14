"""`sc-ros average`: the weighted mean of checkpoints of one network (the shipped model's recipe)."""

import pytest
import torch

from sc_ros.cli import main as cli_main
from sc_ros.model.checkpoint import CheckpointError, load_model, read_checkpoint, save_checkpoint, save_release
from sc_ros.model.config import ModelConfig
from sc_ros.model.network import StereoCenterNet
from sc_ros.train.average import average_checkpoints

CFG = ModelConfig(input_width=128, input_height=64)


def _ckpt(path, seed, cfg=CFG):
    torch.manual_seed(seed)
    model = StereoCenterNet(cfg)
    for p in model.parameters():
        p.data.normal_()
    return save_checkpoint(path, model, cfg, optimizer=torch.optim.SGD(model.parameters(), lr=0.1))


def test_the_average_is_the_weighted_mean_of_every_float_tensor(tmp_path):
    a, b = _ckpt(tmp_path / "a.pt", 0), _ckpt(tmp_path / "b.pt", 1)
    out = average_checkpoints([a, b], [3, 1], tmp_path / "avg.pt")
    sa, sb, so = (read_checkpoint(p)["model"] for p in (a, b, out))
    n_float = 0
    for k, v in so.items():
        if v.is_floating_point():
            torch.testing.assert_close(v, 0.75 * sa[k] + 0.25 * sb[k])
            n_float += 1
        else:
            assert torch.equal(v, sa[k])                      # counters from the first
    assert n_float > 50
    ck = read_checkpoint(out)
    assert "optimizer" not in ck and [s["weight"] for s in ck["averaged_from"]] == [0.75, 0.25]
    model, meta = load_model(out)                              # loads strictly as a network
    assert meta["class_names"] == ("Car",)


def test_an_int8_release_is_averaged_as_its_float_weights(tmp_path):
    a, b = _ckpt(tmp_path / "a.pt", 0), _ckpt(tmp_path / "b.pt", 1)
    rel = save_release(b, tmp_path / "b_release.pt")
    out = average_checkpoints([a, rel], None, tmp_path / "avg.pt")
    sa, sr, so = (read_checkpoint(p)["model"] for p in (a, rel, out))
    k = next(k for k, v in sr.items() if v.ndim == 4)
    torch.testing.assert_close(so[k], 0.5 * sa[k] + 0.5 * sr[k])


def test_mismatched_networks_and_bad_weights_are_refused_with_the_reason(tmp_path, capsys):
    a = _ckpt(tmp_path / "a.pt", 0)
    two = ModelConfig(input_width=128, input_height=64, class_names=("Car", "Pedestrian"))
    other = _ckpt(tmp_path / "c.pt", 0, two)
    with pytest.raises(CheckpointError, match="model config differs .* class_names"):
        average_checkpoints([a, other], None, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="2 weights for 3 checkpoints"):
        average_checkpoints([a, a, a], [1, 1], tmp_path / "x.pt")
    assert cli_main(["average", str(a), str(tmp_path / "missing.pt"), "--out", str(tmp_path / "x.pt")]) == 2
    assert "missing.pt: checkpoint not found" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()


def test_a_file_written_before_a_config_field_existed_averages_with_a_newer_one(tmp_path):
    # the shipped release stores no ``class_thresholds`` (it predates the field); a training
    # checkpoint of today stores {} — the same config, so they average
    a, b = _ckpt(tmp_path / "a.pt", 0), _ckpt(tmp_path / "b.pt", 1)
    ck = read_checkpoint(a)
    del ck["model_config"]["class_thresholds"]
    torch.save(ck, a)
    out = average_checkpoints([a, b], None, tmp_path / "avg.pt")
    sa, sb, so = (read_checkpoint(p)["model"] for p in (a, b, out))
    k = next(k for k, v in sa.items() if v.ndim == 4)
    torch.testing.assert_close(so[k], 0.5 * sa[k] + 0.5 * sb[k])
    ck = read_checkpoint(b)
    ck["model_config"]["class_thresholds"] = {"Car": 0.5}                 # a real difference still refuses
    torch.save(ck, b)
    with pytest.raises(CheckpointError, match="differs .* class_thresholds"):
        average_checkpoints([a, b], None, tmp_path / "x.pt")
