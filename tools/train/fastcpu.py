"""CPU speed-ups for training the reference DVANet with Debian's PyTorch (mathematically exact).

Debian's torch 1.13 links the netlib *reference* BLAS, so every op that PyTorch routes to BLAS
(THNN 1x1 convolutions when single-threaded, ConvTranspose3d via im2col+gemm) is ~10x slower than
the oneDNN (mkldnn) kernels.  Two rewrites that do not change the function, the parameters or the
state_dict:

* 1x1 Conv2d / 1x1x1 Conv3d: dilation 1 -> 2.  A 1x1 kernel has a single tap, so dilation has no effect
  on the result, but it makes PyTorch's backend selection pick oneDNN instead of THNN.
* ConvTranspose3d (groups 1, dilation 1): computed as a regular Conv3d of the zero-upsampled
  input with the flipped, transposed kernel (the textbook identity), which runs on oneDNN.

`patch_model(model)` applies both in place; `check_equivalence()` verifies them numerically.
"""
from __future__ import annotations

import types

import torch
import torch.nn as nn
import torch.nn.functional as F


def _convtranspose3d_as_conv(self: nn.ConvTranspose3d, x, output_size=None):
    assert output_size is None
    s = self.stride
    p = self.padding
    op = self.output_padding
    k = self.kernel_size
    N, C, D, H, W = x.shape
    if any(v != 1 for v in s):
        up = x.new_zeros((N, C, (D - 1) * s[0] + 1, (H - 1) * s[1] + 1, (W - 1) * s[2] + 1))
        up[:, :, ::s[0], ::s[1], ::s[2]] = x
    else:
        up = x
    lo = [k[i] - 1 - p[i] for i in range(3)]
    hi = [k[i] - 1 - p[i] + op[i] for i in range(3)]
    assert min(lo) >= 0
    up = F.pad(up, (lo[2], hi[2], lo[1], hi[1], lo[0], hi[0]))
    w = self.weight.transpose(0, 1).flip(2, 3, 4)
    return F.conv3d(up, w, self.bias)


def patch_model(model: nn.Module) -> dict:
    n1 = nt = 0
    for m in model.modules():
        if isinstance(m, (nn.Conv2d, nn.Conv3d)) and all(v == 1 for v in m.kernel_size) and \
                all(v == 0 for v in m.padding) and all(v == 1 for v in m.dilation):
            m.dilation = (2,) * len(m.kernel_size)
            n1 += 1
        elif isinstance(m, nn.ConvTranspose3d) and m.groups == 1 and \
                all(v == 1 for v in m.dilation):
            m.forward = types.MethodType(_convtranspose3d_as_conv, m)
            nt += 1
    return {"conv1x1(x1)": n1, "convtranspose3d": nt}


def check_equivalence(model_cls, maxdisp=64, H=64, W=128, tol=1e-9) -> float:
    """Same weights, patched vs unpatched, train-mode outputs and gradients on random input, in
    float64 (float32 differences through a randomly initialised deep net are pure rounding noise
    amplified by train-mode BatchNorm, so the exact check is done in float64)."""
    torch.manual_seed(0)
    a = model_cls(maxdisp).double()
    b = model_cls(maxdisp).double()
    b.load_state_dict(a.state_dict())
    patch_model(b)
    a.train()
    b.train()
    L = torch.randn(2, 3, H, W, dtype=torch.float64)
    R = torch.randn(2, 3, H, W, dtype=torch.float64)
    oa = a(L, R)
    ob = b(L, R)
    err = max(float((x - y).abs().max()) for x, y in zip(oa, ob))
    sum(o.mean() for o in oa).backward()
    sum(o.mean() for o in ob).backward()
    ga = dict(a.named_parameters())
    gmax = max(float(p.grad.abs().max()) for p in a.parameters() if p.grad is not None)
    gerr = 0.0  # per tensor, relative to its own scale (floored at 1e-4 of the largest gradient)
    for n, p in b.named_parameters():
        if p.grad is not None:
            ref = ga[n].grad
            scale = max(float(ref.abs().max()), 1e-4 * gmax)
            gerr = max(gerr, float((p.grad - ref).abs().max()) / scale)
    if err > tol or gerr > tol:
        raise RuntimeError(f"fastcpu patch not equivalent: out {err:.3g}, grad rel {gerr:.3g}")
    return max(err, gerr)
