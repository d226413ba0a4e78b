"""PyTorch reference implementation of the DVANet forward pass.

Written from the project's specification (see docs/design.md).  The module's state_dict has exactly
the 513 names and shapes of shared/dvanet_state_dict.tsv, so an original checkpoint loads with
``model.load_state_dict(torch.load(ckpt, map_location="cpu"), strict=True)``.

Interfaces
----------
* ``DVANet(maxdisp)``; eval mode ``forward(left, right, trace=None) -> (disparity, depth_norm)``,
  each (B, H, W).  Training mode (``model.train()``) returns
  ``(prior_disparity, disparity, depth_norm)``; the prior is regressed from ``att`` (output of
  ``classif_att_dis``) exactly like the final disparity.
* ``trace``: pass a dict and it is filled with the intermediates named in
  shared/official_fixture/README.md (plus ``disparity``/``depth_norm``; ``prior_disparity`` in
  training mode).  NOTE: the official ``fe_first_conv.npy`` and ``fe_l2.npy`` hold the RIGHT
  view (measured: they match the right image to 1e-5 and not the left one, despite the fixture
  README's "(left image)"), so ``trace["fe_first_conv"]``/``trace["fe_l2"]`` are the right view
  too; ``fe_first_conv_left``/``_right`` and ``fe_l2_left``/``_right`` are explicit.
* Works in float64 after ``model.double()``.
* Per-op functional helpers (``conv2d_bn_act``, ``squeeze_excitation``, ``mbconv``,
  ``conv3d_bn_act``, ``deconv3d_bn``, ``hourglass``, ``window_attention``, ``attention_block``,
  ``diff_volume``, ``channel_attention_multiply``, ``softmax_disparity``, ``upsample_bilinear``,
  ``upsample_trilinear``, ``soft_argmin``, ``disparity_regression``, ``depth_regression``) used by
  the modules below and by tools/reference/export_fixtures.py.
* ``pad_to_multiple`` / ``normalize_uint8_rgb`` / ``run_padded`` implement the input pipeline of
  docs/design.md, "Padding and cropping" (pad TOP rows and RIGHT columns with -1 in the normalized domain, crop back).
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Tuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

BN_EPS = 1e-5
LEAKY_SLOPE = 0.01
ATT_HEADS = 16
ATT_WINDOW = 4
MASK_VALUE = -1000.0

# ----------------------------------------------------------------------------------------------
# Activations
# ----------------------------------------------------------------------------------------------


def apply_act(x: torch.Tensor, act: Optional[str]) -> torch.Tensor:
    """act in {None/'none', 'silu', 'relu', 'leaky' (slope 0.01), 'sigmoid'}."""
    if act is None or act == "none":
        return x
    if act == "silu":
        return x * torch.sigmoid(x)
    if act == "relu":
        return F.relu(x)
    if act in ("leaky", "leakyrelu", "leaky_relu"):
        return F.leaky_relu(x, LEAKY_SLOPE)
    if act == "sigmoid":
        return torch.sigmoid(x)
    raise ValueError(f"unknown activation {act!r}")


def make_act(act: str) -> nn.Module:
    if act == "silu":
        return nn.SiLU()
    if act == "relu":
        return nn.ReLU()
    if act in ("leaky", "leakyrelu", "leaky_relu"):
        return nn.LeakyReLU(LEAKY_SLOPE)
    if act == "sigmoid":
        return nn.Sigmoid()
    raise ValueError(f"unknown activation {act!r}")


# ----------------------------------------------------------------------------------------------
# Functional per-op helpers (eval-mode semantics; BN given as (gamma, beta, mean, var) or None)
# ----------------------------------------------------------------------------------------------


def batch_norm(x: torch.Tensor, bn, eps: float = BN_EPS) -> torch.Tensor:
    """Eval BatchNorm for 2D/3D: y = (x - mean)/sqrt(var + eps)*gamma + beta (channel dim 1)."""
    if bn is None:
        return x
    gamma, beta, mean, var = bn
    shape = (1, -1) + (1,) * (x.dim() - 2)
    inv = 1.0 / torch.sqrt(var + eps)
    return (x - mean.view(shape)) * (inv * gamma).view(shape) + beta.view(shape)


def conv2d_bn_act(x, weight, bn=None, stride=1, padding=None, groups=1, act=None, bias=None):
    """Conv2d (padding (k-1)/2 by default) -> optional eval BN -> activation."""
    k = weight.shape[-1]
    if padding is None:
        padding = (k - 1) // 2
    y = F.conv2d(x, weight, bias, stride=stride, padding=padding, groups=groups)
    y = batch_norm(y, bn)
    return apply_act(y, act)


def squeeze_excitation(x, fc1_w, fc1_b, fc2_w, fc2_b):
    """Global average over H,W -> fc1 (1x1 + bias) -> SiLU -> fc2 -> sigmoid -> x * s."""
    s = x.mean(dim=(2, 3), keepdim=True)
    s = F.conv2d(s, fc1_w, fc1_b)
    s = s * torch.sigmoid(s)
    s = F.conv2d(s, fc2_w, fc2_b)
    return x * torch.sigmoid(s)


def mbconv(x, p: Dict[str, torch.Tensor], stride: int, kernel: int, expand: bool):
    """MBConv from a dict of tensors with the checkpoint's relative key names
    ('block.0.0.weight', 'block.0.1.weight', ... as in the state_dict, prefix removed)."""

    def bn(prefix):
        return (p[prefix + ".weight"], p[prefix + ".bias"], p[prefix + ".running_mean"],
                p[prefix + ".running_var"])

    i = 0
    cin = x.shape[1]
    y = x
    if expand:
        y = conv2d_bn_act(y, p[f"block.{i}.0.weight"], bn(f"block.{i}.1"), act="silu")
        i += 1
    hid = y.shape[1]
    y = conv2d_bn_act(y, p[f"block.{i}.0.weight"], bn(f"block.{i}.1"), stride=stride,
                      groups=hid, act="silu")
    i += 1
    y = squeeze_excitation(y, p[f"block.{i}.fc1.weight"], p[f"block.{i}.fc1.bias"],
                           p[f"block.{i}.fc2.weight"], p[f"block.{i}.fc2.bias"])
    i += 1
    y = conv2d_bn_act(y, p[f"block.{i}.0.weight"], bn(f"block.{i}.1"), act=None)
    if stride == 1 and cin == y.shape[1]:
        y = y + x
    return y


def conv3d_bn_act(x, weight, bn=None, stride=1, padding=None, act=None):
    """Conv3d without bias (padding (k-1)/2 by default) -> optional eval BN -> activation."""
    k = weight.shape[-1]
    if padding is None:
        padding = (k - 1) // 2
    y = F.conv3d(x, weight, None, stride=stride, padding=padding)
    y = batch_norm(y, bn)
    return apply_act(y, act)


def deconv3d_bn(x, weight, bn=None, act=None):
    """ConvTranspose3d k3 stride 2 padding 1 output_padding 1, no bias; weight (in, out, 3,3,3)."""
    y = F.conv_transpose3d(x, weight, None, stride=2, padding=1, output_padding=1)
    y = batch_norm(y, bn)
    return apply_act(y, act)


def attention_mask_case(h: int, w: int, window: int = ATT_WINDOW) -> Tuple[int, int, bool]:
    """Returns (pad_b, pad_r, masked) for an H' x W' plane (docs/design.md, "Attention mask rules")."""
    pad_b = (-h) % window
    pad_r = (-w) % window
    return pad_b, pad_r, (pad_b > 0 and pad_r > 0)


def window_attention(x, qkv_w, qkv_b, heads: int = ATT_HEADS, window: int = ATT_WINDOW):
    """Windowed multi-head self-attention (docs/design.md, "Windowed attention"), steps 1-5 WITHOUT final1x1.

    x: (B, C, D, H, W). Returns (B, C, D, H, W) (padding cropped)."""
    B, C, D, H, W = x.shape
    if D % window != 0:
        raise ValueError(f"attention: D'={D} not divisible by {window}")
    hd = C // heads
    scale = hd ** -0.5
    pad_b, pad_r, masked = attention_mask_case(H, W, window)
    xp = F.pad(x, (0, pad_r, 0, pad_b)) if (pad_b or pad_r) else x
    Hp, Wp = H + pad_b, W + pad_r
    nd, nh, nw = D // window, Hp // window, Wp // window
    T = window ** 3
    # (B, C, nd, wd, nh, wh, nw, ww) -> (B, nd, nh, nw, wd, wh, ww, C): windows (d,h,w), tokens
    # (d,h,w) with w fastest.
    t = xp.reshape(B, C, nd, window, nh, window, nw, window)
    t = t.permute(0, 2, 4, 6, 3, 5, 7, 1).reshape(B * nd * nh * nw, T, C)
    qkv = F.linear(t, qkv_w, qkv_b)  # (N, T, 3C): [q | k | v], each [head][head_dim]
    qkv = qkv.reshape(-1, T, 3, heads, hd).permute(2, 0, 3, 1, 4)
    q, k, v = qkv[0], qkv[1], qkv[2]  # (N, heads, T, hd)
    logits = torch.matmul(q * scale, k.transpose(-2, -1))  # (N, heads, T, T)
    if masked:
        rows = torch.arange(Hp, device=x.device) >= (Hp - pad_b)
        cols = torch.arange(Wp, device=x.device) >= (Wp - pad_r)
        flag = (rows[:, None] | cols[None, :])  # (Hp, Wp)
        flag = flag[None].expand(D, Hp, Wp)
        flag = flag.reshape(nd, window, nh, window, nw, window).permute(0, 2, 4, 1, 3, 5)
        flag = flag.reshape(nd * nh * nw, T)
        diff = flag[:, :, None] != flag[:, None, :]  # (nW, T, T)
        mask = torch.zeros(diff.shape, dtype=x.dtype, device=x.device)
        mask = mask.masked_fill(diff, MASK_VALUE)
        mask = mask.repeat(B, 1, 1)[:, None]  # (N, 1, T, T)
        logits = logits + mask
    attn = torch.softmax(logits, dim=-1)
    o = torch.matmul(attn, v)  # (N, heads, T, hd)
    o = o.permute(0, 2, 1, 3).reshape(B, nd, nh, nw, window, window, window, C)
    o = o.permute(0, 7, 1, 4, 2, 5, 3, 6).reshape(B, C, D, Hp, Wp)
    return o[:, :, :, :H, :W]


def attention_block(x, qkv_w, qkv_b, fin_w, fin_b, heads: int = ATT_HEADS):
    """Full attention block: window attention then final1x1 (Conv3d 1x1x1 with bias)."""
    o = window_attention(x, qkv_w, qkv_b, heads)
    return F.conv3d(o, fin_w, fin_b)


def hourglass(x, p: Dict[str, torch.Tensor], trace=None, name=None):
    """Hourglass from a dict with relative checkpoint keys ('conv1.0.0.weight', ...)."""

    def bn(prefix):
        return (p[prefix + ".weight"], p[prefix + ".bias"], p[prefix + ".running_mean"],
                p[prefix + ".running_var"])

    c1 = conv3d_bn_act(x, p["conv1.0.0.weight"], bn("conv1.0.1"), stride=2, act="relu")
    c2 = conv3d_bn_act(c1, p["conv2.0.0.weight"], bn("conv2.0.1"), act="relu")
    c3 = conv3d_bn_act(c2, p["conv3.0.0.weight"], bn("conv3.0.1"), stride=2, act="relu")
    c4 = conv3d_bn_act(c3, p["conv4.0.0.weight"], bn("conv4.0.1"), act="relu")
    a = attention_block(c4, p["attention_block.qkv_3d.weight"], p["attention_block.qkv_3d.bias"],
                        p["attention_block.final1x1.weight"], p["attention_block.final1x1.bias"])
    if trace is not None and name is not None:
        trace[name + "_attention_block"] = a
    r2 = conv3d_bn_act(c2, p["redir2.0.weight"], bn("redir2.1"), padding=0)
    c5 = F.relu(deconv3d_bn(a, p["conv5.0.weight"], bn("conv5.1")) + r2)
    r1 = conv3d_bn_act(x, p["redir1.0.weight"], bn("redir1.1"), padding=0)
    return F.relu(deconv3d_bn(c5, p["conv6.0.weight"], bn("conv6.1")) + r1)


def diff_volume(fl, fr, D: int, groups: int = 32):
    """V(g,d,y,x) = mean_{c in g}(FL(c,y,x) - FR(c,y,x-d)) for x >= d, 0 for x < d.

    fl, fr: (B, C, H, W); returns (B, groups, D, H, W)."""
    B, C, H, W = fl.shape
    if C % groups != 0:
        raise ValueError("channels not divisible by groups")
    cpg = C // groups
    vol = fl.new_zeros((B, groups, D, H, W))
    for d in range(D):
        if d == 0:
            vol[:, :, 0] = (fl - fr).reshape(B, groups, cpg, H, W).mean(dim=2)
        elif d < W:
            vol[:, :, d, :, d:] = (fl[..., d:] - fr[..., :-d]).reshape(
                B, groups, cpg, H, W - d).mean(dim=2)
    return vol


def channel_attention_multiply(volume, f_att):
    """V * sigmoid(F_att), broadcast over disparity. volume (B,G,D,H,W), f_att (B,G,H,W)."""
    return volume * torch.sigmoid(f_att).unsqueeze(2)


def softmax_disparity(x):
    """Softmax over the disparity axis (dim 2) of (B, C, D, H, W)."""
    return torch.softmax(x, dim=2)


def upsample_bilinear(x, size):
    return F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=True)


def upsample_trilinear(x, size):
    return F.interpolate(x, size=tuple(size), mode="trilinear", align_corners=True)


def soft_argmin(cost):
    """cost: (B, D, H, W) logits; softmax over D; sum_d d * P(d). Returns (B, H, W)."""
    p = torch.softmax(cost, dim=1)
    d = torch.arange(cost.shape[1], dtype=cost.dtype, device=cost.device).view(1, -1, 1, 1)
    return (p * d).sum(dim=1)


def disparity_regression(logits, maxdisp: int, H: int, W: int):
    """logits (B,1,D,h,w) -> trilinear align_corners to (maxdisp,H,W) -> soft-argmin."""
    up = upsample_trilinear(logits, (maxdisp, H, W)).squeeze(1)
    return soft_argmin(up)


def depth_regression(f_att, H: int, W: int):
    """Z = sum_c softmax_c(up(F_att)) * c/(C-1), up = bilinear align_corners to (H, W).

    The weights c/(C-1) are formed in float32 as c * float32(1/(C-1)) whatever the run's dtype:
    that is what the original float64 run evidently did (its depth_norm_fp64 is matched to 6e-14
    this way, vs 5e-8 with exact float64 c/31). The difference is <= 6e-8, immaterial for
    float32 implementations."""
    up = upsample_bilinear(f_att, (H, W))
    p = torch.softmax(up, dim=1)
    C = f_att.shape[1]
    c = depth_weights(C).to(dtype=f_att.dtype, device=f_att.device).view(1, -1, 1, 1)
    return (p * c).sum(dim=1)


def depth_weights(C: int = 32) -> torch.Tensor:
    """float32 c * float32(1/(C-1)), c = 0..C-1 (see depth_regression)."""
    return torch.arange(C, dtype=torch.float32) * torch.tensor(1.0 / (C - 1), dtype=torch.float32)


def module_params(module: nn.Module) -> Dict[str, torch.Tensor]:
    """Relative state_dict of a submodule (parameters and buffers) for the functional helpers."""
    return dict(module.state_dict())


# ----------------------------------------------------------------------------------------------
# Modules (key layout = original checkpoints)
# ----------------------------------------------------------------------------------------------


class ConvBNAct(nn.Sequential):
    """<p>.0 = Conv2d (no bias, padding (k-1)/2), <p>.1 = BatchNorm2d, <p>.2 = act (optional)."""

    def __init__(self, cin, cout, k, stride=1, groups=1, act: Optional[str] = "silu"):
        layers = [nn.Conv2d(cin, cout, k, stride, (k - 1) // 2, groups=groups, bias=False),
                  nn.BatchNorm2d(cout, eps=BN_EPS)]
        if act is not None:
            layers.append(make_act(act))
        super().__init__(*layers)


class SqueezeExcitation(nn.Module):
    def __init__(self, c, sq):
        super().__init__()
        self.fc1 = nn.Conv2d(c, sq, 1)
        self.fc2 = nn.Conv2d(sq, c, 1)

    def forward(self, x):
        s = x.mean(dim=(2, 3), keepdim=True)
        s = self.fc2(F.silu(self.fc1(s)))
        return x * torch.sigmoid(s)


class MBConv(nn.Module):
    def __init__(self, cin, cout, expand, k, stride):
        super().__init__()
        hid = cin * expand
        layers = []
        if hid != cin:
            layers.append(ConvBNAct(cin, hid, 1, act="silu"))
        layers.append(ConvBNAct(hid, hid, k, stride, groups=hid, act="silu"))
        layers.append(SqueezeExcitation(hid, max(1, cin // 4)))
        layers.append(ConvBNAct(hid, cout, 1, act=None))
        self.block = nn.Sequential(*layers)
        self.use_res = stride == 1 and cin == cout

    def forward(self, x):
        y = self.block(x)
        return y + x if self.use_res else y


def _stage(cin, cout, expand, k, stride, n):
    blocks = [MBConv(cin, cout, expand, k, stride)]
    for _ in range(n - 1):
        blocks.append(MBConv(cout, cout, expand, k, 1))
    return nn.Sequential(*blocks)


class _UnusedConvBN(nn.Module):
    """feature_extraction.final_conv.0.{conv,bn}: present in checkpoints, never used."""

    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=BN_EPS)


class FeatureExtraction(nn.Module):
    def __init__(self):
        super().__init__()
        self.first_conv = nn.Sequential(ConvBNAct(3, 32, 9), ConvBNAct(32, 32, 7),
                                        ConvBNAct(32, 32, 5))
        self.l1 = _stage(32, 32, 1, 5, 2, 2)
        self.l2 = _stage(32, 64, 6, 3, 2, 1)
        self.l3 = _stage(64, 128, 6, 3, 1, 2)
        self.l4 = _stage(128, 128, 6, 3, 1, 2)
        self.depth_l1 = _stage(64, 64, 6, 3, 1, 2)
        self.depth_l2 = _stage(64, 32, 6, 3, 1, 1)
        self.depth_l3 = _stage(32, 32, 6, 3, 1, 2)
        self.final_conv = nn.Sequential(_UnusedConvBN(32, 1))

    def forward(self, x, with_depth: bool, trace=None, suffix: str = ""):
        x = self.first_conv(x)
        if trace is not None:
            trace["fe_first_conv" + suffix] = x
        x = self.l1(x)
        l2 = self.l2(x)
        if trace is not None:
            trace["fe_l2" + suffix] = l2
        feat = self.l4(self.l3(l2))
        if not with_depth:
            return feat, None
        f_att = self.depth_l3(self.depth_l2(self.depth_l1(l2)))
        if trace is not None:
            trace["fe_depth_l3"] = f_att
        return feat, f_att


def convbn3d(cin, cout, k=3, stride=1, pad=1):
    return nn.Sequential(nn.Conv3d(cin, cout, k, stride, pad, bias=False),
                         nn.BatchNorm3d(cout, eps=BN_EPS))


class AttentionBlock(nn.Module):
    def __init__(self, c=128, heads=ATT_HEADS):
        super().__init__()
        self.heads = heads
        self.qkv_3d = nn.Linear(c, 3 * c)
        self.final1x1 = nn.Conv3d(c, c, 1)

    def forward(self, x):
        o = window_attention(x, self.qkv_3d.weight, self.qkv_3d.bias, self.heads)
        return self.final1x1(o)


class Hourglass(nn.Module):
    def __init__(self, c=32):
        super().__init__()
        self.conv1 = nn.Sequential(convbn3d(c, 2 * c, 3, 2, 1), nn.ReLU())
        self.conv2 = nn.Sequential(convbn3d(2 * c, 2 * c, 3, 1, 1), nn.ReLU())
        self.conv3 = nn.Sequential(convbn3d(2 * c, 4 * c, 3, 2, 1), nn.ReLU())
        self.conv4 = nn.Sequential(convbn3d(4 * c, 4 * c, 3, 1, 1), nn.ReLU())
        self.attention_block = AttentionBlock(4 * c)
        self.conv5 = nn.Sequential(
            nn.ConvTranspose3d(4 * c, 2 * c, 3, padding=1, output_padding=1, stride=2,
                               bias=False), nn.BatchNorm3d(2 * c, eps=BN_EPS))
        self.conv6 = nn.Sequential(
            nn.ConvTranspose3d(2 * c, c, 3, padding=1, output_padding=1, stride=2, bias=False),
            nn.BatchNorm3d(c, eps=BN_EPS))
        self.redir1 = convbn3d(c, c, 1, 1, 0)
        self.redir2 = convbn3d(2 * c, 2 * c, 1, 1, 0)

    def forward(self, x, trace=None, name=None):
        c1 = self.conv1(x)
        c2 = self.conv2(c1)
        c3 = self.conv3(c2)
        c4 = self.conv4(c3)
        a = self.attention_block(c4)
        if trace is not None and name is not None:
            trace[name + "_attention_block"] = a
        c5 = F.relu(self.conv5(a) + self.redir2(c2))
        return F.relu(self.conv6(c5) + self.redir1(x))


def _run_seq(seq: nn.Sequential, x, trace=None, name=None):
    """Run a Sequential, passing the trace into Hourglass members (name '<name>_<idx>')."""
    for idx, m in seq.named_children():
        if isinstance(m, Hourglass):
            x = m(x, trace, f"{name}_{idx}" if name else None)
        else:
            x = m(x)
    return x


class DVANet(nn.Module):
    def __init__(self, maxdisp: int = 192):
        super().__init__()
        if maxdisp % 64 != 0 or maxdisp <= 0:
            raise ValueError(f"maxdisp must be a positive multiple of 64, got {maxdisp}")
        self.maxdisp = maxdisp
        self.num_groups = 32
        self.feature_extraction = FeatureExtraction()
        self.dres_att_dis = nn.Sequential(convbn3d(32, 32), nn.LeakyReLU(LEAKY_SLOPE),
                                          Hourglass(32), convbn3d(32, 32),
                                          nn.LeakyReLU(LEAKY_SLOPE))
        self.classif_att_dis = nn.Sequential(convbn3d(32, 32), nn.ReLU(),
                                             nn.Conv3d(32, 1, 3, 1, 1, bias=False))
        self.volume_agg = nn.Sequential(convbn3d(32, 32), nn.ReLU(), convbn3d(32, 32), nn.ReLU(),
                                        Hourglass(32), convbn3d(32, 32), nn.ReLU(),
                                        convbn3d(32, 32), nn.ReLU(),
                                        nn.Conv3d(32, 32, 3, 1, 1, bias=False))
        self.dres0 = nn.Sequential(convbn3d(32, 32), nn.ReLU(), convbn3d(32, 32), nn.ReLU(),
                                   convbn3d(32, 32), nn.ReLU())
        self.dres1 = Hourglass(32)
        self.classif0 = nn.Sequential(convbn3d(32, 32), nn.ReLU(), convbn3d(32, 32), nn.ReLU(),
                                      convbn3d(32, 32), nn.ReLU(),
                                      nn.Conv3d(32, 1, 3, 1, 1, bias=False))

    def forward(self, left, right, trace: Optional[dict] = None):
        if left.dim() != 4 or left.shape != right.shape or left.shape[1] != 3:
            raise ValueError(f"expected two (B,3,H,W) tensors of the same shape, got "
                             f"{tuple(left.shape)} and {tuple(right.shape)}")
        H, W = left.shape[-2:]
        if H % 16 != 0 or W % 16 != 0:
            raise ValueError(f"H and W must be multiples of 16, got {H}x{W} (pad with "
                             f"pad_to_multiple / run_padded)")
        D = self.maxdisp // 4

        fl, f_att = self.feature_extraction(left, True, trace, "_left")
        fr, _ = self.feature_extraction(right, False, trace, "_right")
        if trace is not None:
            trace["features_left"] = fl
            trace["features_right"] = fr
            # The official fixture's fe_first_conv.npy / fe_l2.npy hold the RIGHT view (the
            # original capture kept the last call of the shared extractor, although its README
            # says "left"); the un-suffixed names follow the files, the suffixed ones are explicit.
            trace["fe_first_conv"] = trace["fe_first_conv_right"]
            trace["fe_l2"] = trace["fe_l2_right"]

        att_c = torch.sigmoid(f_att)
        depth_norm = depth_regression(f_att, H, W)
        vol = diff_volume(fl, fr, D, self.num_groups)
        vol_att = vol * att_c.unsqueeze(2)
        if trace is not None:
            trace["channel_attention"] = att_c
            trace["volume_diff"] = vol
            trace["volume_attended"] = vol_att

        c_agg = _run_seq(self.volume_agg, vol_att, trace, "volume_agg")
        x = _run_seq(self.dres_att_dis, c_agg, trace, "dres_att_dis")
        att = self.classif_att_dis(x)
        c_tda = c_agg * softmax_disparity(att)
        c = self.dres0(c_tda)
        c = self.dres1(c, trace, "dres1")
        logits = self.classif0(c)
        disparity = disparity_regression(logits, self.maxdisp, H, W)
        if trace is not None:
            trace["volume_agg"] = c_agg
            trace["classif_att_dis"] = att
            trace["dres1"] = c
            trace["classif0"] = logits
            trace["disparity"] = disparity
            trace["depth_norm"] = depth_norm
        if self.training:
            prior = disparity_regression(att, self.maxdisp, H, W)
            if trace is not None:
                trace["prior_disparity"] = prior
            return prior, disparity, depth_norm
        return disparity, depth_norm


# ----------------------------------------------------------------------------------------------
# Input pipeline (docs/design.md, "Input normalisation" and "Padding and cropping")
# ----------------------------------------------------------------------------------------------


def normalize_uint8_rgb(img: np.ndarray, dtype=torch.float32) -> torch.Tensor:
    """HxWx3 uint8 RGB -> (1,3,H,W) tensor, x/255 then (x-0.5)/0.5.

    Computed in float32 (bit-identical to the official input_left/right.npy), then cast to
    `dtype`; so a float64 run sees exactly the float32 network input, as the official fp64 run
    did."""
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError("expected an HxWx3 uint8 RGB image")
    t = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))).to(torch.float32)
    t = (t / 255.0 - 0.5) / 0.5
    return t.unsqueeze(0).to(dtype)


def pad_to_multiple(img, multiple: int = 32, value: float = -1.0):
    """Pad the TOP rows and RIGHT columns of a (..., H, W) tensor/array with `value` (-1 in the
    normalized domain) up to multiples of `multiple`. Returns (padded, top_pad, right_pad)."""
    H, W = img.shape[-2:]
    top_pad = (-H) % multiple
    right_pad = (-W) % multiple
    if isinstance(img, np.ndarray):
        widths = [(0, 0)] * (img.ndim - 2) + [(top_pad, 0), (0, right_pad)]
        return np.pad(img, widths, mode="constant", constant_values=value), top_pad, right_pad
    if top_pad == 0 and right_pad == 0:
        return img, 0, 0
    return F.pad(img, (0, right_pad, top_pad, 0), mode="constant", value=value), top_pad, right_pad


def run_padded(model: DVANet, left_uint8_rgb: np.ndarray, right_uint8_rgb: np.ndarray,
               multiple: int = 32, trace: Optional[dict] = None):
    """Normalize two HxWx3 uint8 RGB images, pad top/right with -1 to a multiple of 32, run the
    model (in its own dtype), crop back out[top_pad:, :W]. Returns numpy (disparity, depth_norm),
    each H x W in the model's dtype."""
    dtype = next(model.parameters()).dtype
    H, W = left_uint8_rgb.shape[:2]
    L = normalize_uint8_rgb(left_uint8_rgb, dtype)
    R = normalize_uint8_rgb(right_uint8_rgb, dtype)
    L, top, _ = pad_to_multiple(L, multiple)
    R, _, _ = pad_to_multiple(R, multiple)
    with torch.no_grad():
        out = model(L, R, trace=trace)
    disp, depth = out[-2], out[-1]
    disp = disp[0, top:, :W].cpu().numpy()
    depth = depth[0, top:, :W].cpu().numpy()
    return disp, depth


def load_checkpoint(model: nn.Module, path: str) -> nn.Module:
    sd = torch.load(path, map_location="cpu")
    model.load_state_dict(sd, strict=True)
    return model
