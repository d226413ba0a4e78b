#!/usr/bin/python3
"""Regenerate the test fixtures under tests/data/ (ops/ and e2e/) that the C++ tests read.

usage: /usr/bin/python3 tools/reference/export_fixtures.py [--ops] [--e2e] [--official DIR]
       (no flag: both ops and e2e)

Everything is seeded (per-case seed = crc32 of the case name) and reproducible. Inputs and
weights are stored as float32; expected outputs are computed in float64 from those float32
values (cast exactly) and stored as float64. All .npy files are little-endian, C order,
format version 1.0. Layout and formats: tests/data/README.md.
"""
import argparse
import os
import shutil
import sys
import time
import zlib

import numpy as np
import torch
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import dvanet_ref as ref  # noqa: E402

DATA = os.path.join(REPO, "tests", "data")
MOTO = "/usr/lib/python3/dist-packages/skimage/data/motorcycle_{}.png"
F64 = torch.float64


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

def shape_str(shape):
    return "x".join(str(int(s)) for s in shape) if len(shape) else "scalar"


def save_npy(path, arr):
    arr = np.ascontiguousarray(arr)
    if arr.dtype == np.float32:
        arr = arr.astype("<f4", copy=False)
    elif arr.dtype == np.float64:
        arr = arr.astype("<f8", copy=False)
    else:
        raise TypeError(f"{path}: unexpected dtype {arr.dtype}")
    np.save(path, arr, allow_pickle=False)
    with open(path, "rb") as f:
        head = f.read(8)
    assert head[:6] == b"\x93NUMPY" and head[6] == 1 and head[7] == 0, path  # version 1.0


def check_npy_v1(path):
    with open(path, "rb") as f:
        head = f.read(8)
    if not (head[:6] == b"\x93NUMPY" and head[6] == 1 and head[7] == 0):
        raise RuntimeError(f"{path}: not a version 1.0 .npy file")


class Case:
    """One ops case folder: float32 tensors in, float64 out.npy, params.txt."""

    def __init__(self, root, name, op):
        self.name = name
        self.dir = os.path.join(root, name)
        os.makedirs(self.dir, exist_ok=True)
        self.rng = np.random.default_rng(zlib.crc32(name.encode()))
        self.params = [("op", op)]
        self.inputs = []   # file stems of float32 tensors (inputs + weights)

    def p(self, **kw):
        for k, v in kw.items():
            self.params.append((k, v))

    def randn(self, *shape, scale=1.0):
        return (self.rng.standard_normal(shape) * scale).astype(np.float32)

    def uniform(self, lo, hi, *shape):
        return self.rng.uniform(lo, hi, shape).astype(np.float32)

    def put(self, stem, arr):
        """Store a float32 input/weight; returns it as a float64 torch tensor."""
        arr = np.asarray(arr, dtype=np.float32)
        save_npy(os.path.join(self.dir, stem + ".npy"), arr)
        self.inputs.append(stem)
        self.params.append((stem + "_shape", shape_str(arr.shape)))
        return torch.from_numpy(arr.astype(np.float64))

    def bn(self, c):
        g = self.put("bn_gamma", 1.0 + 0.25 * self.randn(c))
        b = self.put("bn_beta", 0.1 * self.randn(c))
        m = self.put("bn_mean", 0.1 * self.randn(c))
        v = self.put("bn_var", self.uniform(0.5, 1.5, c))
        self.p(bn=1, bn_eps="1e-5")
        return (g, b, m, v)

    def bn_named(self, prefix, c):
        g = self.put(prefix + ".weight", 1.0 + 0.25 * self.randn(c))
        b = self.put(prefix + ".bias", 0.1 * self.randn(c))
        m = self.put(prefix + ".running_mean", 0.1 * self.randn(c))
        v = self.put(prefix + ".running_var", self.uniform(0.5, 1.5, c))
        return g, b, m, v

    def out(self, t, stem="out"):
        a = t.detach().to(F64).numpy()
        save_npy(os.path.join(self.dir, stem + ".npy"), a)
        self.params.append((stem + "_shape", shape_str(a.shape)))

    def finish(self):
        self.params.append(("inputs", ",".join(self.inputs)))
        with open(os.path.join(self.dir, "params.txt"), "w") as f:
            for k, v in self.params:
                f.write(f"{k}={v}\n")


def _attention_forced_mask(x, qw, qb, fw, fb, masked):
    """Attention block with the mask decision forced (diagnostic only: shows that a fixture
    distinguishes the mask quirk of docs/design.md, "Attention mask rules")."""
    orig = ref.attention_mask_case
    try:
        ref.attention_mask_case = lambda h, w, window=4: ((-h) % window, (-w) % window, masked)
        a = ref.window_attention(x, qw, qb)
    finally:
        ref.attention_mask_case = orig
    return torch.nn.functional.conv3d(a, fw, fb)


# ----------------------------------------------------------------------------------------------
# ops cases
# ----------------------------------------------------------------------------------------------

def export_ops(root):
    if os.path.isdir(root):
        shutil.rmtree(root)
    os.makedirs(root)
    names = []

    def new(name, op):
        names.append(name)
        return Case(root, name, op)

    acts = ["silu", "relu", "leaky", "none"]
    # --- conv2d + BN + act: dense / depthwise / 1x1 -------------------------------------------
    H, W = 13, 27
    for kind in ("dense", "dw"):
        for ki, k in enumerate((3, 5, 7, 9)):
            for s in (1, 2):
                act = acts[(ki * 2 + s - 1) % len(acts)] if kind == "dense" else "silu"
                cin, cout = (5, 7) if kind == "dense" else (7, 7)
                groups = 1 if kind == "dense" else cin
                c = new(f"conv2d_{kind}_k{k}_s{s}_{act}", "conv2d_bn_act")
                c.p(cin=cin, cout=cout, kernel=k, stride=s, padding=(k - 1) // 2, groups=groups,
                    act=act, leaky_slope="0.01", bias=0)
                x = c.put("x", c.randn(1, cin, H, W))
                w = c.put("weight", c.randn(cout, cin // groups, k, k,
                                            scale=1.0 / np.sqrt(cin // groups * k * k)))
                bn = c.bn(cout)
                c.out(ref.conv2d_bn_act(x, w, bn, stride=s, groups=groups, act=act))
                c.finish()
    for s in (1, 2):
        act = "none" if s == 1 else "silu"
        c = new(f"conv2d_1x1_s{s}_{act}", "conv2d_bn_act")
        c.p(cin=5, cout=7, kernel=1, stride=s, padding=0, groups=1, act=act,
            leaky_slope="0.01", bias=0)
        x = c.put("x", c.randn(1, 5, H, W))
        w = c.put("weight", c.randn(7, 5, 1, 1, scale=1 / np.sqrt(5)))
        bn = c.bn(7)
        c.out(ref.conv2d_bn_act(x, w, bn, stride=s, act=act))
        c.finish()
    # first_conv shape: 3 -> 32 k9 (the only cin=3 conv of the net), on an odd image
    c = new("conv2d_dense_k9_s1_cin3_silu", "conv2d_bn_act")
    c.p(cin=3, cout=32, kernel=9, stride=1, padding=4, groups=1, act="silu",
        leaky_slope="0.01", bias=0)
    x = c.put("x", c.uniform(-1, 1, 1, 3, 11, 19))
    w = c.put("weight", c.randn(32, 3, 9, 9, scale=1 / np.sqrt(3 * 81)))
    bn = c.bn(32)
    c.out(ref.conv2d_bn_act(x, w, bn, act="silu"))
    c.finish()

    # --- squeeze-excitation ---------------------------------------------------------------------
    for ch, sq in ((12, 3), (7, 1)):
        c = new(f"se_c{ch}_sq{sq}", "squeeze_excitation")
        c.p(channels=ch, squeeze=sq)
        x = c.put("x", c.randn(1, ch, H, W))
        w1 = c.put("fc1.weight", c.randn(sq, ch, 1, 1, scale=1 / np.sqrt(ch)))
        b1 = c.put("fc1.bias", 0.1 * c.randn(sq))
        w2 = c.put("fc2.weight", c.randn(ch, sq, 1, 1, scale=1 / np.sqrt(sq)))
        b2 = c.put("fc2.bias", 0.1 * c.randn(ch))
        c.out(ref.squeeze_excitation(x, w1, b1, w2, b2))
        c.finish()

    # --- MBConv -----------------------------------------------------------------------------------
    mb = [  # name, cin, cout, expand ratio, k, stride
        ("mbconv_e6_k3_s1_res", 5, 5, 6, 3, 1),
        ("mbconv_e6_k3_s1_nores", 8, 12, 6, 3, 1),
        ("mbconv_e6_k3_s2", 5, 7, 6, 3, 2),
        ("mbconv_e1_k5_s1_res", 8, 8, 1, 5, 1),
        ("mbconv_e1_k5_s2", 8, 8, 1, 5, 2),
    ]
    for name, cin, cout, e, k, s in mb:
        c = new(name, "mbconv")
        hid = cin * e
        expand = hid != cin
        sq = max(1, cin // 4)
        res = int(s == 1 and cin == cout)
        c.p(cin=cin, cout=cout, expand_ratio=e, expand=int(expand), hidden=hid, kernel=k,
            stride=s, squeeze=sq, residual=res,
            layout=("block.0=expand 1x1+BN+SiLU,block.1=depthwise+BN+SiLU,block.2=SE,"
                    "block.3=project 1x1+BN" if expand else
                    "block.0=depthwise+BN+SiLU,block.1=SE,block.2=project 1x1+BN"))
        x = c.put("x", c.randn(1, cin, H, W))
        pd = {}
        i = 0
        if expand:
            pd[f"block.{i}.0.weight"] = c.put(f"block.{i}.0.weight",
                                              c.randn(hid, cin, 1, 1, scale=1 / np.sqrt(cin)))
            for kk, v in zip(("weight", "bias", "running_mean", "running_var"),
                             c.bn_named(f"block.{i}.1", hid)):
                pd[f"block.{i}.1.{kk}"] = v
            i += 1
        pd[f"block.{i}.0.weight"] = c.put(f"block.{i}.0.weight",
                                          c.randn(hid, 1, k, k, scale=1.0 / k))
        for kk, v in zip(("weight", "bias", "running_mean", "running_var"),
                         c.bn_named(f"block.{i}.1", hid)):
            pd[f"block.{i}.1.{kk}"] = v
        i += 1
        pd[f"block.{i}.fc1.weight"] = c.put(f"block.{i}.fc1.weight",
                                            c.randn(sq, hid, 1, 1, scale=1 / np.sqrt(hid)))
        pd[f"block.{i}.fc1.bias"] = c.put(f"block.{i}.fc1.bias", 0.1 * c.randn(sq))
        pd[f"block.{i}.fc2.weight"] = c.put(f"block.{i}.fc2.weight",
                                            c.randn(hid, sq, 1, 1, scale=1 / np.sqrt(sq)))
        pd[f"block.{i}.fc2.bias"] = c.put(f"block.{i}.fc2.bias", 0.1 * c.randn(hid))
        i += 1
        pd[f"block.{i}.0.weight"] = c.put(f"block.{i}.0.weight",
                                          c.randn(cout, hid, 1, 1, scale=1 / np.sqrt(hid)))
        for kk, v in zip(("weight", "bias", "running_mean", "running_var"),
                         c.bn_named(f"block.{i}.1", cout)):
            pd[f"block.{i}.1.{kk}"] = v
        c.p(bn_eps="1e-5")
        c.out(ref.mbconv(x, pd, stride=s, kernel=k, expand=expand))
        c.finish()

    # --- conv3d + BN + act ------------------------------------------------------------------------
    D3, H3, W3 = 6, 13, 11
    c3 = [  # name, cin, cout, k, stride, bn, act
        ("conv3d_k3_s1_relu", 5, 7, 3, 1, True, "relu"),
        ("conv3d_k3_s2_relu", 5, 7, 3, 2, True, "relu"),
        ("conv3d_k1_s1_bn", 5, 7, 1, 1, True, "none"),
        ("conv3d_k3_s1_leaky", 5, 7, 3, 1, True, "leaky"),
        ("conv3d_k3_s1_nobn_cout1", 7, 1, 3, 1, False, "none"),
    ]
    for name, cin, cout, k, s, has_bn, act in c3:
        c = new(name, "conv3d_bn_act")
        c.p(cin=cin, cout=cout, kernel=k, stride=s, padding=(k - 1) // 2, act=act,
            leaky_slope="0.01", bias=0)
        x = c.put("x", c.randn(1, cin, D3, H3, W3))
        w = c.put("weight", c.randn(cout, cin, k, k, k, scale=1 / np.sqrt(cin * k ** 3)))
        bn = c.bn(cout) if has_bn else None
        if not has_bn:
            c.p(bn=0)
        c.out(ref.conv3d_bn_act(x, w, bn, stride=s, act=act))
        c.finish()

    # --- ConvTranspose3d k3 s2 p1 op1 + BN -------------------------------------------------------
    for name, cin, cout, shp in (("deconv3d_k3_s2_bn", 7, 5, (3, 5, 4)),
                                 ("deconv3d_k3_s2_bn_b", 6, 9, (2, 3, 7))):
        c = new(name, "deconv3d_bn")
        c.p(cin=cin, cout=cout, kernel=3, stride=2, padding=1, output_padding=1, act="none",
            bias=0, weight_layout="cin x cout x kd x kh x kw (ConvTranspose3d)")
        x = c.put("x", c.randn(1, cin, *shp))
        w = c.put("weight", c.randn(cin, cout, 3, 3, 3, scale=1 / np.sqrt(cin * 27 / 8)))
        bn = c.bn(cout)
        c.out(ref.deconv3d_bn(x, w, bn))
        c.finish()

    # --- group-wise difference volume ------------------------------------------------------------
    for name, ch, g, D, h, w in (("diff_volume_c20_g5_d7", 20, 5, 7, 13, 27),
                                 ("diff_volume_c128_g32_d6", 128, 32, 6, 3, 5),
                                 ("diff_volume_c8_g2_d9_wide", 8, 2, 9, 4, 6)):
        c = new(name, "diff_volume")
        c.p(channels=ch, groups=g, disparities=D, height=h, width=w,
            formula="out[g,d,y,x]=mean_{c in g}(left[c,y,x]-right[c,y,x-d]) if x>=d else 0")
        fl = c.put("left", c.randn(1, ch, h, w))
        fr = c.put("right", c.randn(1, ch, h, w))
        c.out(ref.diff_volume(fl, fr, D, g))
        c.finish()

    # --- channel-attention multiply --------------------------------------------------------------
    c = new("channel_attention_multiply", "channel_attention_multiply")
    c.p(formula="out[g,d,y,x]=volume[g,d,y,x]*sigmoid(f_att[g,y,x])")
    v = c.put("volume", c.randn(1, 6, 5, 7, 9))
    fa = c.put("f_att", 2.0 * c.randn(1, 6, 7, 9))
    c.out(ref.channel_attention_multiply(v, fa))
    c.finish()

    # --- attention block --------------------------------------------------------------------------
    # One set of random weights shared by all attention cases (space budget), stored once in
    # ops/attention_weights/; each case's params.txt names it as weights_dir.
    wdir = os.path.join(root, "attention_weights")
    os.makedirs(wdir)
    wr = np.random.default_rng(zlib.crc32(b"attention_weights"))
    wts = {
        "qkv_3d.weight": (wr.standard_normal((384, 128)) / np.sqrt(128)).astype(np.float32),
        "qkv_3d.bias": (0.1 * wr.standard_normal(384)).astype(np.float32),
        "final1x1.weight": (wr.standard_normal((128, 128, 1, 1, 1)) / np.sqrt(128)).astype(
            np.float32),
        "final1x1.bias": (0.1 * wr.standard_normal(128)).astype(np.float32),
    }
    with open(os.path.join(wdir, "params.txt"), "w") as f:
        f.write("op=weights\nused_by=attention_*\n")
        for k, v in wts.items():
            save_npy(os.path.join(wdir, k + ".npy"), v)
            f.write(f"{k}_shape={shape_str(v.shape)}\n")
    qw, qb, fw, fb = (torch.from_numpy(wts[k].astype(np.float64)) for k in
                      ("qkv_3d.weight", "qkv_3d.bias", "final1x1.weight", "final1x1.bias"))
    for name, Dp, Hp, Wp, with_attn in (("attention_nopad_4x8", 4, 4, 8, False),
                                        ("attention_padr_4x6", 4, 4, 6, False),
                                        ("attention_padb_6x4", 4, 6, 4, False),
                                        ("attention_both_6x6", 4, 6, 6, False),
                                        ("attention_both_5x3", 4, 5, 3, False)):
        c = new(name, "attention_block")
        pad_b, pad_r, masked = ref.attention_mask_case(Hp, Wp)
        c.p(channels=128, heads=16, head_dim=8, window=4, scale="8^-0.5", D=Dp, H=Hp, W=Wp,
            pad_b=pad_b, pad_r=pad_r, mask=int(masked), mask_value=-1000,
            weights_dir="../attention_weights",
            weights="qkv_3d.weight,qkv_3d.bias,final1x1.weight,final1x1.bias",
            qkv_layout="out channel t*128+h*8+j: t=0 q,1 k,2 v; head h")
        x = c.put("x", c.randn(1, 128, Dp, Hp, Wp))
        a = ref.window_attention(x, qw, qb)
        if with_attn:
            c.p(attn_out="window attention output before final1x1 (float64)")
            c.out(a, "attn_out")
        out = torch.nn.functional.conv3d(a, fw, fb)
        c.out(out)
        if pad_b or pad_r:
            # how much the mask quirk matters here: output with the mask forced the other way
            alt = _attention_forced_mask(x, qw, qb, fw, fb, not masked)
            c.p(max_abs_diff_if_mask_case_flipped=f"{(alt - out).abs().max().item():.3e}")
        c.finish()

    # --- hourglass (weights from the official checkpoint, prefix dres1.) -------------------------
    c = new("hourglass_dres1_ckpt", "hourglass")
    sd = torch.load(os.path.join(DATA, "e2e", "official", "weights.ckpt"), map_location="cpu")
    hp = {k[len("dres1."):]: v.to(F64) for k, v in sd.items()
          if k.startswith("dres1.") and not k.endswith("num_batches_tracked")}
    Dh, Hh, Wh = 16, 8, 4
    pb, pr, mk = ref.attention_mask_case(Hh // 4, Wh // 4)
    c.p(channels=32, D=Dh, H=Hh, W=Wh, weights="../../e2e/official/weights.ckpt",
        prefix="dres1.", attention_D=Dh // 4, attention_H=Hh // 4, attention_W=Wh // 4,
        attention_pad_b=pb, attention_pad_r=pr, attention_mask=int(mk),
        attention_out="output of attention_block (after final1x1), float64")
    x = c.put("x", np.maximum(c.randn(1, 32, Dh, Hh, Wh), 0))
    tr = {}
    o = ref.hourglass(x, hp, tr, "hg")
    c.out(tr["hg_attention_block"], "attention_out")
    c.out(o)
    c.finish()

    # --- softmax over disparity, upsampling, regressions ---------------------------------------
    c = new("softmax_disparity", "softmax_disparity")
    c.p(axis=2, note="softmax over D of (1,C,D,H,W)")
    x = c.put("x", 3.0 * c.randn(1, 3, 7, 5, 9))
    c.out(ref.softmax_disparity(x))
    c.finish()

    c = new("upsample_bilinear_7x13_to_25x49", "upsample_bilinear")
    c.p(align_corners=1, out_height=25, out_width=49)
    x = c.put("x", c.randn(1, 5, 7, 13))
    c.out(ref.upsample_bilinear(x, (25, 49)))
    c.finish()

    c = new("upsample_trilinear_5x7x13_to_20x25x37", "upsample_trilinear")
    c.p(align_corners=1, out_depth=20, out_height=25, out_width=37)
    x = c.put("x", c.randn(1, 1, 5, 7, 13))
    c.out(ref.upsample_trilinear(x, (20, 25, 37)))
    c.finish()

    c = new("soft_argmin_d20", "soft_argmin")
    c.p(axis=1, formula="out[y,x]=sum_d d*softmax_d(x[d,y,x]), d=0..D-1")
    x = c.put("x", 3.0 * c.randn(1, 20, 7, 9))
    c.out(ref.soft_argmin(x))
    c.finish()

    c = new("disparity_regression_5x7x13_md20", "disparity_regression")
    c.p(maxdisp=20, height=25, width=49,
        formula="trilinear align_corners (1,1,D,h,w)->(maxdisp,H,W), softmax over d, sum d*P")
    x = c.put("x", 3.0 * c.randn(1, 1, 5, 7, 13))
    c.out(ref.disparity_regression(x, 20, 25, 49))
    c.finish()

    c = new("depth_regression_7x13_to_25x49", "depth_regression")
    c.p(channels=32, height=25, width=49,
        formula="bilinear align_corners to (H,W), softmax over 32 channels, sum_c P*w_c",
        weights_note="w_c = float32(c)*float32(1/31) (original code's float32 constants)")
    x = c.put("x", 3.0 * c.randn(1, 32, 7, 13))
    c.out(ref.depth_regression(x, 25, 49))
    c.finish()

    with open(os.path.join(root, "INDEX.txt"), "w") as f:
        for n in names:
            f.write(n + "\n")
    print(f"ops: {len(names)} cases written to {root}")
    return names


# ----------------------------------------------------------------------------------------------
# e2e cases
# ----------------------------------------------------------------------------------------------

OFFICIAL_FILES = ["weights.ckpt", "input_left.npy", "input_right.npy", "left.png", "right.png",
                  "disparity_fp64.npy", "depth_norm_fp64.npy", "features_left.npy",
                  "features_right.npy", "fe_l2.npy", "fe_depth_l3.npy", "channel_attention.npy",
                  "volume_diff.npy", "volume_agg_4_attention_block.npy", "classif_att_dis.npy",
                  "classif0.npy"]

# name, maxdisp, (x0, y0, width, height) crop of the 370x250 resized Motorcycle pair
E2E_CASES = [
    ("md192_64x128", 192, (120, 100, 128, 64)),
    ("crop_100x150", 64, (90, 75, 150, 100)),
    ("mask_both_96x96", 64, (150, 90, 96, 96)),
    ("mask_padr_128x96", 64, (180, 60, 96, 128)),
    ("mask_padb_96x128", 64, (40, 130, 128, 96)),
    ("md192_mask_both_90x84", 192, (200, 100, 84, 90)),
]


def motorcycle_pair():
    imgs = []
    for side in ("left", "right"):
        im = Image.open(MOTO.format(side)).convert("RGB").resize((370, 250), Image.BILINEAR)
        imgs.append(im)
    return imgs


def case_geometry(H, W, maxdisp):
    Hp, Wp = H + (-H) % 32, W + (-W) % 32
    ah, aw = Hp // 16, Wp // 16
    pb, pr, mk = ref.attention_mask_case(ah, aw)
    mask_case = "none" if (pb == 0 and pr == 0) else ("both" if mk else "one_pad_unmasked")
    return [("maxdisp", maxdisp), ("height", H), ("width", W), ("padded_height", Hp),
            ("padded_width", Wp), ("top_pad", Hp - H), ("right_pad", Wp - W),
            ("volume_disparities", maxdisp // 4), ("attention_D", maxdisp // 16),
            ("attention_H", ah), ("attention_W", aw), ("attention_pad_b", pb),
            ("attention_pad_r", pr), ("attention_mask_case", mask_case)]


def write_case_txt(path, items, extra=()):
    with open(path, "w") as f:
        for k, v in list(items) + list(extra):
            f.write(f"{k}={v}\n")


def export_e2e(root, official):
    if os.path.isdir(root):
        shutil.rmtree(root)
    off = os.path.join(root, "official")
    os.makedirs(off)
    for fn in OFFICIAL_FILES:
        shutil.copyfile(os.path.join(official, fn), os.path.join(off, fn))
        if fn.endswith(".npy"):
            check_npy_v1(os.path.join(off, fn))
    write_case_txt(os.path.join(off, "case.txt"), case_geometry(128, 256, 64),
                   [("source", "copy of shared/official_fixture (original code's outputs)"),
                    ("note_fe_l2", "fe_l2.npy is the RIGHT view (see README)")])
    print(f"e2e/official: copied {len(OFFICIAL_FILES)} files")

    ckpt = os.path.join(off, "weights.ckpt")
    sd = torch.load(ckpt, map_location="cpu")
    left_full, right_full = motorcycle_pair()
    summary = []
    for name, maxdisp, (x0, y0, w, h) in E2E_CASES:
        d = os.path.join(root, name)
        os.makedirs(d)
        box = (x0, y0, x0 + w, y0 + h)
        left_full.crop(box).save(os.path.join(d, "left.png"))
        right_full.crop(box).save(os.path.join(d, "right.png"))
        L = np.array(Image.open(os.path.join(d, "left.png")).convert("RGB"))
        R = np.array(Image.open(os.path.join(d, "right.png")).convert("RGB"))
        assert L.shape == (h, w, 3) and L.dtype == np.uint8
        model = ref.DVANet(maxdisp)
        model.load_state_dict(sd, strict=True)
        model.eval()
        t0 = time.time()
        d32, z32 = ref.run_padded(model.float(), L, R)
        t1 = time.time()
        d64, z64 = ref.run_padded(model.double(), L, R)
        t2 = time.time()
        assert d64.shape == (h, w) and d64.dtype == np.float64
        save_npy(os.path.join(d, "disparity_fp64.npy"), d64)
        save_npy(os.path.join(d, "depth_norm_fp64.npy"), z64)
        save_npy(os.path.join(d, "disparity_f32.npy"), d32.astype(np.float32))
        ed = np.abs(d32.astype(np.float64) - d64)
        ez = np.abs(z32.astype(np.float64) - z64)
        geo = case_geometry(h, w, maxdisp)
        write_case_txt(os.path.join(d, "case.txt"), geo,
                       [("crop_x0", x0), ("crop_y0", y0),
                        ("source", "Motorcycle pair (skimage), PIL bilinear resize to 370x250, "
                                   "crop [x0,x0+width) x [y0,y0+height)"),
                        ("weights", "../official/weights.ckpt"),
                        ("f32_vs_f64_disparity_mean", f"{ed.mean():.3e}"),
                        ("f32_vs_f64_disparity_max", f"{ed.max():.3e}"),
                        ("f32_vs_f64_depth_norm_max", f"{ez.max():.3e}")])
        g = dict(geo)
        line = (f"e2e/{name}: maxdisp {maxdisp}, {h}x{w} (padded {g['padded_height']}x"
                f"{g['padded_width']}, attention {g['attention_D']}x{g['attention_H']}x"
                f"{g['attention_W']} pads b{g['attention_pad_b']} r{g['attention_pad_r']} "
                f"mask {g['attention_mask_case']}): f32 vs f64 disparity mean {ed.mean():.3e} "
                f"max {ed.max():.3e} px, depth_norm max {ez.max():.3e}; disparity range "
                f"[{d64.min():.2f}, {d64.max():.2f}]  ({t1 - t0:.0f}s f32, {t2 - t1:.0f}s f64)")
        print(line, flush=True)
        summary.append(line)
    return summary


def du(path):
    total = 0
    for dp, _, fns in os.walk(path):
        for fn in fns:
            total += os.path.getsize(os.path.join(dp, fn))
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ops", action="store_true", help="only the ops cases")
    ap.add_argument("--e2e", action="store_true", help="only the e2e cases")
    ap.add_argument("--official", default=os.path.normpath(
        os.path.join(REPO, "..", "shared", "official_fixture")))
    args = ap.parse_args()
    torch.set_num_threads(2)
    do_ops = args.ops or not args.e2e
    do_e2e = args.e2e or not args.ops
    os.makedirs(DATA, exist_ok=True)
    if do_e2e:
        export_e2e(os.path.join(DATA, "e2e"), args.official)
    if do_ops:
        if not os.path.exists(os.path.join(DATA, "e2e", "official", "weights.ckpt")):
            raise SystemExit("run with --e2e first (the hourglass case reads "
                             "tests/data/e2e/official/weights.ckpt)")
        export_ops(os.path.join(DATA, "ops"))
    print(f"tests/data: {du(DATA) / 1e6:.2f} MB in files")


if __name__ == "__main__":
    main()
