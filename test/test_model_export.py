"""Export: the traced graph equals eager torch; ONNX and OpenVINO IR files checked per head against torch."""

import pytest
import torch

from sc_ros import cli
from sc_ros.model.checkpoint import save_checkpoint
from sc_ros.model.config import ModelConfig
from sc_ros.model.export import REL_TOL, ExportWrapper, head_differences
from sc_ros.model.network import StereoCenterNet

torch.set_num_threads(2)
W, H = 128, 64


@pytest.mark.parametrize("backbone", ["resnet18", "dla34"])
def test_traced_export_graph_matches_eager(backbone):
    """torch.onnx's exporter records this trace; it must equal eager (no data-dependent branches)."""
    torch.manual_seed(0)
    cfg = ModelConfig(backbone=backbone, input_width=W, input_height=H)
    wrapper = ExportWrapper(StereoCenterNet(cfg).eval(), cfg)
    left, right = torch.rand(1, 3, H, W) * 255, torch.rand(1, 3, H, W) * 255
    with torch.no_grad():
        traced = torch.jit.trace(wrapper, (left, right), check_trace=False)
        l2, r2 = torch.rand(2, 3, H, W) * 255, torch.rand(2, 3, H, W) * 255  # another batch size too
        for got, want in zip(traced(l2, r2), wrapper(l2, r2)):
            torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
    assert wrapper.names == tuple(cfg.head_spec())


def _worst_rel(msg: str) -> float:
    return float(msg.split(" of its output scale")[0].rsplit("= ", 1)[1])


def test_export_cli_matches_torch_in_onnxruntime(tmp_path, capsys):
    """The real export: ONNX file written, checked, run in onnxruntime; every head within REL_TOL
    of its own output scale."""
    cfg = ModelConfig(input_width=W, input_height=H)
    ckpt = save_checkpoint(tmp_path / "m.pt", StereoCenterNet(cfg), cfg)
    out = tmp_path / "m.onnx"
    rc = cli.main(["export", "--checkpoint", str(ckpt), "--onnx", str(out)])
    msg = capsys.readouterr().out
    assert rc == 0 and out.is_file(), msg
    assert "checked with onnxruntime" in msg
    assert _worst_rel(msg) <= REL_TOL
    assert not list(tmp_path.glob(".*.tmp")) and not list(tmp_path.glob("*.tmp"))
    assert cli.main(["export", "--checkpoint", str(tmp_path / "missing.pt"), "--onnx", str(out)]) == 1
    # --no-check says the check was skipped, never that onnxruntime is missing
    rc = cli.main(["export", "--checkpoint", str(ckpt), "--out", str(tmp_path / "n.onnx"), "--no-check"])
    msg = capsys.readouterr().out
    assert rc == 0 and "not run (--no-check)" in msg and "not installed" not in msg


def test_export_openvino_ir_matches_torch(tmp_path, capsys):
    cfg = ModelConfig(input_width=W, input_height=H)
    ckpt = save_checkpoint(tmp_path / "m.pt", StereoCenterNet(cfg), cfg)
    out = tmp_path / "ir" / "m.xml"
    rc = cli.main(["export", "--checkpoint", str(ckpt), "--out", str(out), "--format", "openvino"])
    msg = capsys.readouterr().out
    assert rc == 0 and out.is_file() and out.with_suffix(".bin").is_file(), msg
    assert "checked with openvino" in msg and _worst_rel(msg) <= REL_TOL
    assert sorted(p.name for p in out.parent.iterdir()) == ["m.bin", "m.xml"]


def test_per_head_tolerance_is_relative_to_the_head_scale():
    """A 1e-4 error on a head of scale 100 passes; the same error on a head of scale 0.01 fails."""
    names = ("big", "small")
    want = [torch.full((1, 1, 2, 2), 100.0), torch.full((1, 1, 2, 2), 0.01)]
    got = [w.numpy() + 1e-4 for w in want]
    d = head_differences(got, want, names)
    assert d["big"]["rel"] == pytest.approx(1e-6, rel=1e-2) and d["big"]["rel"] <= REL_TOL
    assert d["small"]["rel"] == pytest.approx(1e-2, rel=1e-2) and d["small"]["rel"] > REL_TOL


def test_export_shipped_model_with_defaults(tmp_path, capsys):
    """The issue's failing case: the shipped model at its own input size, default tolerance."""
    from sc_ros.pipeline.detector import default_model_path

    out = tmp_path / "r18.onnx"
    rc = cli.main(["export", "--checkpoint", str(default_model_path()), "--out", str(out)])
    msg = capsys.readouterr().out
    assert rc == 0 and out.is_file(), msg
    assert _worst_rel(msg) <= REL_TOL


def test_export_int8_ir_of_the_shipped_model(tmp_path, capsys):
    """``--int8``: the IR the node's precision int8 runs (quantised ops in the graph), checked on a
    generator frame against INT8_REL_TOL; refused for ONNX."""
    from sc_ros.model.export import INT8_REL_TOL
    from sc_ros.pipeline.detector import default_model_path

    out = tmp_path / "ir" / "r18_int8.xml"
    rc = cli.main(["export", "--checkpoint", str(default_model_path()), "--out", str(out), "--int8"])
    msg = capsys.readouterr().out
    assert rc == 0 and f"tolerance {INT8_REL_TOL}" in msg, msg
    assert _worst_rel(msg) <= INT8_REL_TOL
    assert sorted(p.name for p in out.parent.iterdir()) == ["r18_int8.bin", "r18_int8.xml"]
    assert "FakeQuantize" in out.read_text()
    rc = cli.main(["export", "--checkpoint", str(default_model_path()), "--out", str(tmp_path / "m.onnx"), "--int8"])
    assert rc == 1 and "--int8 needs --format openvino" in capsys.readouterr().err
