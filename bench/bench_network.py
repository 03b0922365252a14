"""Network benchmarks (area "network"): CPU forward latency, training speed, FLOP efficiency.

All on 2 threads, random weights, one stereo pair (B = 1: both images go through the
backbone, as in deployment). Records:

- ``network.{r18,dla34}_forward_ms_{1280x384,640x192}``: the automatically selected fast
  path (:func:`sc_ros.model.infer.select_precision`, "auto"); ``..._fp32`` the exact
  fp32 path measured in the same run (the baseline);
- ``network.r18_forward_ms_1280x384_compiled``: torch.compile (inductor, frozen bf16
  weights) where it compiles here, for information: the product does not depend on it;
- ``network.train_it_per_s_cpu``: ResNet-18 training steps per second at 640x192, batch 4,
  bf16 autocast + channels_last where the CPU has bf16 units (the small CPU config);
- ``network.r18_fraction_of_matmul_ceiling``: achieved conv FLOP rate of the ResNet-18
  network at 1280x384 over the rate of a 4096x4096 matmul in the same precision and the
  same run. MACs are counted with forward hooks on every conv layer.

Run: ``.venv/bin/python -m bench.run network`` (about 3-5 minutes).
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
from torch import nn

from bench.common import median_time, record, write_results
from sc_ros.model.config import ModelConfig
from sc_ros.model.infer import Predictor, select_precision
from sc_ros.model.losses import StereoLoss
from sc_ros.model.network import StereoCenterNet
from sc_ros.model.targets import ObjectsGT, encode_targets

THREADS = 2


def count_macs(model: nn.Module, left: torch.Tensor, right: torch.Tensor) -> int:
    """Multiply-accumulates of every Conv2d / ConvTranspose2d in one forward (hooks)."""
    total = [0]

    def hook(mod, inp, out):
        if isinstance(mod, nn.ConvTranspose2d):
            x = inp[0]
            total[0] += x.numel() * mod.out_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1]
        else:
            k = mod.in_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1]
            total[0] += out.numel() * k

    hs = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    with torch.no_grad():
        model(left, right)
    for h in hs:
        h.remove()
    return total[0]


def matmul_gflops(dtype: torch.dtype, n: int = 4096) -> float:
    a = torch.randn(n, n).to(dtype)
    b = torch.randn(n, n).to(dtype)
    t = median_time(lambda: torch.mm(a, b), repeats=5, warmup=2)
    return 2 * n ** 3 / t / 1e9


def forward_ms(model, cfg, precision, w, h, repeats):
    pred = Predictor(model, cfg, precision=precision)
    left = torch.rand(1, 3, h, w) * 255
    right = torch.rand(1, 3, h, w) * 255
    t = median_time(lambda: pred.forward(left, right), repeats=repeats, warmup=1)
    return t * 1000, pred.plan.name


def compiled_ms(model, w, h) -> float | None:
    """torch.compile with frozen bf16 weights; None where inductor is unavailable/fails."""
    try:
        import torch._inductor.config as ic

        ic.freezing = True
        m = model.eval().to(memory_format=torch.channels_last).bfloat16()
        left = (torch.rand(1, 3, h, w) * 255).bfloat16().contiguous(memory_format=torch.channels_last)
        cm = torch.compile(m)
        with torch.no_grad():
            t = median_time(lambda: cm(left, left), repeats=7, warmup=3)
        return t * 1000
    except Exception as e:  # noqa: BLE001 - informational record only
        print(f"torch.compile unavailable here: {type(e).__name__}: {e}")
        return None
    finally:
        model.float()


def train_it_per_s(w=640, h=192, b=4, steps=4) -> tuple[float, str]:
    cfg = ModelConfig(input_width=w, input_height=h)
    torch.manual_seed(0)
    plan = select_precision("auto")
    model = StereoCenterNet(cfg)
    fmt = torch.channels_last if plan.channels_last else torch.contiguous_format
    model.to(memory_format=fmt)
    crit = StereoLoss(tuple(cfg.head_spec()))
    t = encode_targets(ObjectsGT.empty(), cfg)
    t = {k: torch.from_numpy(np.stack([v] * b)) for k, v in t.items()}
    left = (torch.rand(b, 3, h, w) * 255).contiguous(memory_format=fmt)
    opt = torch.optim.AdamW(list(model.parameters()) + list(crit.parameters()), lr=1e-4)

    def step():
        with plan.autocast():
            raw = model(left, left)
        loss, _ = crit(raw, t)
        opt.zero_grad()
        loss.backward()
        opt.step()

    sec = median_time(step, repeats=steps, warmup=1)
    return 1.0 / sec, plan.name


def main() -> None:
    torch.set_num_threads(THREADS)
    quick = os.environ.get("SC_BENCH_QUICK") == "1"
    records = []
    auto = select_precision("auto")
    dtype = auto.dtype or torch.float32
    ceiling = matmul_gflops(dtype)
    ceiling_fp32 = matmul_gflops(torch.float32)
    records.append(record("network.matmul_gflops_4096", ceiling, "GFLOP/s", better="higher",
                          precision="bf16" if auto.dtype is not None else "fp32", threads=THREADS))
    records.append(record("network.matmul_gflops_4096_fp32", ceiling_fp32, "GFLOP/s", better="higher",
                          threads=THREADS))

    for backbone in ("resnet18", "dla34"):
        cfg = ModelConfig(backbone=backbone)
        torch.manual_seed(0)
        model = StereoCenterNet(cfg).eval()
        short = "r18" if backbone == "resnet18" else "dla34"
        for w, h in ((1280, 384), (640, 192)):
            rep = 3 if backbone == "dla34" else 7
            fast, name = forward_ms(model, cfg, "auto", w, h, rep)
            exact, _ = forward_ms(model, cfg, "fp32", w, h, 1 if (quick or backbone == "dla34") else 3)
            base = f"network.{short}_forward_ms_{w}x{h}_fp32"
            records.append(record(base, exact, "ms", precision="fp32", threads=THREADS))
            records.append(record(f"network.{short}_forward_ms_{w}x{h}", fast, "ms", baseline=base,
                                  precision=name, threads=THREADS, speedup_vs_fp32=exact / fast))
            if backbone == "resnet18" and w == 1280:
                left = torch.rand(1, 3, h, w) * 255
                macs = count_macs(model, left, left)
                achieved = 2 * macs / (fast / 1000) / 1e9
                achieved32 = 2 * macs / (exact / 1000) / 1e9
                records.append(record("network.r18_fraction_of_matmul_ceiling", achieved / ceiling, "fraction",
                                      goal=0.8, better="higher", baseline="network.matmul_gflops_4096",
                                      gmac=macs / 1e9, achieved_gflops=achieved, ceiling_gflops=ceiling,
                                      precision=name))
                records.append(record("network.r18_fraction_of_matmul_ceiling_fp32", achieved32 / ceiling_fp32,
                                      "fraction", goal=0.6, better="higher",
                                      baseline="network.matmul_gflops_4096_fp32", gmac=macs / 1e9,
                                      achieved_gflops=achieved32, ceiling_gflops=ceiling_fp32))
                if not quick:
                    t0 = time.perf_counter()
                    c = compiled_ms(model, w, h)
                    if c is not None:
                        records.append(record("network.r18_forward_ms_1280x384_compiled", c, "ms",
                                              baseline=f"network.r18_forward_ms_{w}x{h}", precision="bf16 weights",
                                              compile_and_measure_s=time.perf_counter() - t0,
                                              note="informational; the product runs eager"))
    ips, name = train_it_per_s()
    records.append(record("network.train_it_per_s_cpu", ips, "it/s", better="higher", precision=name,
                          input="640x192", batch=4, backbone="resnet18", threads=THREADS))
    write_results("network", records)


if __name__ == "__main__":
    main()
