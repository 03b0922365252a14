"""Pure-torch modulated deformable conv against a slow explicit-loop reference."""

import numpy as np
import torch
import torch.nn.functional as F

from sc_ros.model.dcn import ModulatedDeformConv2d, deform_conv2d


def reference(x, offset_y, offset_x, mask, weight, bias, stride, padding, dilation):
    """Explicit loops over output pixels and taps, bilinear sampling by hand (float64).

    Out-of-image corners contribute 0 (DCNv2 semantics).
    """
    n, c, h, w = x.shape
    o, _, kh, kw = weight.shape
    ho, wo = offset_y.shape[-2:]
    out = np.zeros((n, o, ho, wo))

    def pix(b, yy, xx):
        return x[b, :, yy, xx] if (0 <= yy < h and 0 <= xx < w) else np.zeros(c)

    for b in range(n):
        for i in range(ho):
            for j in range(wo):
                acc = bias.copy()
                for ti in range(kh):
                    for tj in range(kw):
                        t = ti * kw + tj
                        py = i * stride - padding + ti * dilation + offset_y[b, t, i, j]
                        px = j * stride - padding + tj * dilation + offset_x[b, t, i, j]
                        y0, x0 = int(np.floor(py)), int(np.floor(px))
                        fy, fx = py - y0, px - x0
                        v = ((1 - fy) * (1 - fx) * pix(b, y0, x0) + (1 - fy) * fx * pix(b, y0, x0 + 1)
                             + fy * (1 - fx) * pix(b, y0 + 1, x0) + fy * fx * pix(b, y0 + 1, x0 + 1))
                        acc = acc + weight[:, :, ti, tj] @ (v * mask[b, t, i, j])
                out[b, :, i, j] = acc
    return out


def _case(stride, padding, dilation, seed, scale=2.5):
    rng = np.random.default_rng(seed)
    n, c, h, w, o = 2, 3, 7, 6, 4
    ho = (h + 2 * padding - dilation * 2 - 1) // stride + 1
    wo = (w + 2 * padding - dilation * 2 - 1) // stride + 1
    x = rng.normal(size=(n, c, h, w))
    oy = rng.normal(scale=scale, size=(n, 9, ho, wo))
    ox = rng.normal(scale=scale, size=(n, 9, ho, wo))
    m = rng.uniform(size=(n, 9, ho, wo))
    wt = rng.normal(size=(o, c, 3, 3))
    b = rng.normal(size=o)
    return x, oy, ox, m, wt, b


def test_matches_reference_with_random_offsets():
    for stride, padding, dilation, seed in [(1, 1, 1, 0), (2, 1, 1, 1), (1, 2, 2, 2)]:
        x, oy, ox, m, wt, b = _case(stride, padding, dilation, seed)
        t = [torch.from_numpy(a) for a in (x, oy, ox, m, wt, b)]
        got = deform_conv2d(*t, stride=stride, padding=padding, dilation=dilation).numpy()
        want = reference(x, oy, ox, m, wt, b, stride, padding, dilation)
        # Large offsets send many taps outside the image: the zero-padding rule is exercised.
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=1e-9)


def test_zero_offsets_unit_mask_equal_plain_conv():
    x, oy, ox, m, wt, b = _case(1, 1, 1, 3)
    t = [torch.from_numpy(a) for a in (x, oy, ox, m, wt, b)]
    zero = torch.zeros_like(t[1])
    got = deform_conv2d(t[0], zero, zero, torch.ones_like(t[3]), t[4], t[5], 1, 1, 1)
    want = F.conv2d(t[0], t[4], t[5], 1, 1)
    torch.testing.assert_close(got, want, atol=1e-10, rtol=1e-10)


def test_layer_gradients_reach_offsets_and_bf16_runs():
    torch.manual_seed(0)
    layer = ModulatedDeformConv2d(8, 8)
    x = torch.randn(1, 8, 12, 10)
    # Initial offsets are zero and the mask 0.5: half a plain conv.
    torch.testing.assert_close(layer(x), 0.5 * F.conv2d(x, layer.weight, None, 1, 1) + layer.bias.view(1, -1, 1, 1),
                               atol=1e-5, rtol=1e-5)
    layer(x).square().sum().backward()
    assert layer.conv_offset_mask.weight.grad.abs().sum() > 0
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = layer(x)
    assert y.dtype == torch.bfloat16
    rel = (y.float() - layer(x)).norm() / layer(x).norm()
    assert rel < 0.05
