"""ONNX export: the traced graph equals eager torch; the CLI's behaviour with/without onnx."""

import pytest
import torch

from sc_ros import cli
from sc_ros.model.checkpoint import save_checkpoint
from sc_ros.model.config import ModelConfig
from sc_ros.model.export import ExportWrapper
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


def test_export_cli_matches_torch_in_onnxruntime(tmp_path, capsys):
    """The real export: ONNX file written, checked, run in onnxruntime within 1e-4 of torch."""
    cfg = ModelConfig(input_width=W, input_height=H)
    ckpt = save_checkpoint(tmp_path / "m.pt", StereoCenterNet(cfg), cfg)
    out = tmp_path / "m.onnx"
    rc = cli.main(["export", "--checkpoint", str(ckpt), "--onnx", str(out)])
    msg = capsys.readouterr().out
    assert rc == 0 and out.is_file(), msg
    assert "checked with onnxruntime" in msg
    assert float(msg.rsplit("=", 1)[1]) <= 1e-4
    assert not list(tmp_path.glob("*.tmp"))
    assert cli.main(["export", "--checkpoint", str(tmp_path / "missing.pt"), "--onnx", str(out)]) == 1
