"""Release checkpoints: int8 per-channel weights, expanded on load, close to the float model."""

import torch

from sc_ros.model.checkpoint import expand_int8_state, load_model, pack_int8_state, save_checkpoint, save_release
from sc_ros.model.config import ModelConfig
from sc_ros.model.network import StereoCenterNet


def test_int8_pack_round_trip_error_is_bounded_per_channel():
    torch.manual_seed(0)
    w = torch.randn(16, 8, 3, 3) * torch.linspace(0.01, 3, 16).view(16, 1, 1, 1)
    packed = pack_int8_state({"conv.weight": w, "bn.bias": torch.randn(16)}, min_numel=1)
    assert packed["conv.weight"]["q"].dtype == torch.int8 and torch.is_tensor(packed["bn.bias"])
    back = expand_int8_state(packed)
    err = (back["conv.weight"] - w).abs().amax(dim=(1, 2, 3))
    assert torch.all(err <= w.abs().amax(dim=(1, 2, 3)) / 127 / 2 + 1e-7)  # half a step of its own scale
    assert torch.equal(back["bn.bias"], packed["bn.bias"])


def test_release_file_is_small_and_loads_strictly(tmp_path):
    torch.manual_seed(0)
    cfg = ModelConfig(input_width=128, input_height=64)
    model = StereoCenterNet(cfg).eval()
    full = save_checkpoint(tmp_path / "full.pt", model, cfg, optimizer=torch.optim.AdamW(model.parameters()))
    rel = save_release(full, tmp_path / "release.pt")
    assert rel.stat().st_size < 0.35 * full.stat().st_size
    m2, meta = load_model(rel)
    assert meta["class_names"] == ("Car",)
    x = torch.rand(1, 3, 64, 128) * 255
    with torch.no_grad():
        a, b = model(x, x), m2(x, x)
    for k in a:
        assert float((a[k] - b[k]).abs().max()) <= 0.05 * float(a[k].abs().max()) + 1e-3, k
