#!/usr/bin/python3
"""Check the PyTorch reference (dvanet_ref.py) against the official fixture.

usage: /usr/bin/python3 tools/reference/check_official.py [FIXTURE_DIR]
       (default: <repo>/../shared/official_fixture)

1. state_dict self-check: names, shapes and dtypes == shared/dvanet_state_dict.tsv (513 keys).
2. Loads weights.ckpt strictly, runs the reference on input_left/right.npy in float32 and float64.
3. Prints max / mean abs error for every fixture file, for both runs.
4. Exits non-zero when out of tolerance:
   - final disparity (float32 and float64 runs) vs disparity_fp64: mean <= 1e-3 px, max <= 0.05 px
   - depth_norm vs depth_norm_fp64: max <= 1e-4
   - float64 reference vs disparity_fp64 and depth_norm_fp64: max <= 1e-6 (measured 4e-11, 6e-14)
   - intermediates (the fixture's are float32 ORIGINAL run outputs): an intermediate passes when
     >= 99.9% of its elements satisfy the strict |a-b| <= 1e-4 + 1e-4*|b| ("strict%"), or else
     the scale-aware |a-b| <= k*1e-4*(max(1, rms(b)) + |b|) ("scaled%"), with k = 1 for the
     float64 run (its difference IS the original float32 run's own rounding) and k = 2 for the
     float32 run (two independent float32 runs). The strict form is unreachable even for the
     exact float64 answer on the deep 3D intermediates (dres1: 96.8% strict in float64) because
     the absolute term 1e-4 is below the original run's float32 noise on values of rms ~14-33.

Note: the official fe_first_conv.npy / fe_l2.npy are the RIGHT view (see dvanet_ref.py); they
are compared with the right-view trace and the left-view error is printed for information.
"""
import os
import sys
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import dvanet_ref as ref  # noqa: E402

INTERMEDIATES = ["fe_first_conv", "fe_l2", "features_left", "features_right", "fe_depth_l3",
                 "channel_attention", "volume_diff", "volume_attended",
                 "volume_agg_4_attention_block", "volume_agg", "classif_att_dis", "dres1",
                 "classif0"]


def tsv_path():
    for p in (os.path.join(REPO, "..", "shared", "dvanet_state_dict.tsv"),
              os.path.join(REPO, "shared", "dvanet_state_dict.tsv")):
        if os.path.exists(p):
            return os.path.normpath(p)
    return None


def check_state_dict(model):
    path = tsv_path()
    if path is None:
        print("state_dict self-check: dvanet_state_dict.tsv not found, SKIPPED")
        return True
    want = []
    with open(path) as f:
        next(f)
        for line in f:
            if line.strip():
                k, dt, shape = line.rstrip("\n").split("\t")
                shp = () if shape == "scalar" else tuple(int(s) for s in shape.split("x"))
                want.append((k, dt, shp))
    sd = model.state_dict()
    got = [(k, str(v.dtype).replace("torch.", ""), tuple(v.shape)) for k, v in sd.items()]
    ok = True
    wk = {k: (d, s) for k, d, s in want}
    gk = {k: (d, s) for k, d, s in got}
    for k in wk:
        if k not in gk:
            print(f"  missing in model: {k}")
            ok = False
        elif wk[k] != gk[k]:
            print(f"  mismatch {k}: tsv {wk[k]} model {gk[k]}")
            ok = False
    for k in gk:
        if k not in wk:
            print(f"  unexpected in model: {k}")
            ok = False
    nparam = sum(v.numel() for k, v in sd.items() if not k.endswith("num_batches_tracked")
                 and "running" not in k)
    print(f"state_dict self-check vs {path}: {len(got)} keys (tsv {len(want)}), "
          f"{nparam} parameters: {'OK' if ok else 'FAIL'}")
    return ok


def run(model, L, R, dtype):
    model = model.to(dtype)
    trace = {}
    t0 = time.time()
    with torch.no_grad():
        disp, depth = model(torch.from_numpy(L).to(dtype), torch.from_numpy(R).to(dtype),
                            trace=trace)
    dt = time.time() - t0
    return {k: v.detach().to(torch.float64).numpy() for k, v in trace.items()}, dt


def main():
    torch.set_num_threads(2)
    fix = sys.argv[1] if len(sys.argv) > 1 else os.path.join(REPO, "..", "shared",
                                                             "official_fixture")
    fix = os.path.normpath(fix)
    print(f"fixture: {fix}")
    failures = []

    model = ref.DVANet(maxdisp=64)
    if not check_state_dict(model):
        failures.append("state_dict layout")
    sd = torch.load(os.path.join(fix, "weights.ckpt"), map_location="cpu")
    model.load_state_dict(sd, strict=True)
    model.eval()
    print("weights.ckpt loaded with strict=True")

    L = np.load(os.path.join(fix, "input_left.npy"))
    R = np.load(os.path.join(fix, "input_right.npy"))
    print(f"input {L.shape} {L.dtype}")

    # input sanity: the PNGs normalize to the .npy inputs
    try:
        from PIL import Image
        for name, arr in (("left", L), ("right", R)):
            img = np.array(Image.open(os.path.join(fix, name + ".png")).convert("RGB"))
            t = ref.normalize_uint8_rgb(img).numpy()
            e = np.abs(t - arr).max()
            print(f"{name}.png normalized vs input_{name}.npy: max abs {e:.3g}")
            if e > 1e-6:
                failures.append(f"{name}.png normalization")
    except Exception as ex:  # pragma: no cover
        print(f"png check skipped: {ex}")

    out32, t32 = run(model, L, R, torch.float32)
    print(f"float32 forward: {t32:.1f} s")
    out64, t64 = run(model, L, R, torch.float64)
    print(f"float64 forward: {t64:.1f} s")

    print()
    print(f"{'file':32s} {'run':5s} {'max_abs':>10s} {'mean_abs':>10s} {'strict%':>9s} "
          f"{'scaled%':>9s}  verdict")

    def row(fname, run_name, a, b, k=None):
        a = a.reshape(b.shape)
        e = np.abs(a - b)
        if k is None:
            print(f"{fname:32s} {run_name:5s} {e.max():10.3e} {e.mean():10.3e}")
            return e.max(), e.mean(), True
        strict = float(np.mean(e <= 1e-4 + 1e-4 * np.abs(b)))
        s = max(1.0, float(np.sqrt(np.mean(b * b))))
        scaled = float(np.mean(e <= k * 1e-4 * (s + np.abs(b))))
        ok = strict >= 0.999 or scaled >= 0.999
        verdict = ("ok (strict)" if strict >= 0.999 else "ok (scaled)") if ok else "FAIL"
        print(f"{fname:32s} {run_name:5s} {e.max():10.3e} {e.mean():10.3e} {100 * strict:9.4f} "
              f"{100 * scaled:9.4f}  {verdict}")
        return e.max(), e.mean(), ok

    for name in INTERMEDIATES:
        b = np.load(os.path.join(fix, name + ".npy")).astype(np.float64)
        for rn, out, k in (("f32", out32, 2.0), ("f64", out64, 1.0)):
            _, _, ok = row(name, rn, out[name], b, k)
            if not ok:
                failures.append(f"{name} ({rn}) out of tolerance")
        if name in ("fe_first_conv", "fe_l2"):
            row(name + " vs LEFT (info)", "f64", out64[name + "_left"], b)

    for name, key in (("disparity", "disparity"), ("depth_norm", "depth_norm")):
        b = np.load(os.path.join(fix, name + ".npy")).astype(np.float64)
        for rn, out in (("f32", out32), ("f64", out64)):
            row(name + " (orig f32)", rn, out[key], b)

    disp64 = np.load(os.path.join(fix, "disparity_fp64.npy"))
    depth64 = np.load(os.path.join(fix, "depth_norm_fp64.npy"))
    for rn, out in (("f32", out32), ("f64", out64)):
        mx, mn, _ = row("disparity_fp64", rn, out["disparity"], disp64)
        if mn > 1e-3 or mx > 0.05:
            failures.append(f"disparity ({rn}) vs fp64: mean {mn:.3g} max {mx:.3g}")
        mx, mn, _ = row("depth_norm_fp64", rn, out["depth_norm"], depth64)
        if mx > 1e-4:
            failures.append(f"depth_norm ({rn}) vs fp64: max {mx:.3g}")

    e = np.abs(out64["disparity"].reshape(disp64.shape) - disp64)
    print(f"\nfloat64 reference vs disparity_fp64: max {e.max():.3e} mean {e.mean():.3e}")
    e2 = np.abs(out64["depth_norm"].reshape(depth64.shape) - depth64)
    print(f"float64 reference vs depth_norm_fp64: max {e2.max():.3e} mean {e2.mean():.3e}")
    if e.max() > 1e-6:
        failures.append(f"float64 reference vs disparity_fp64 max {e.max():.3g} (> 1e-6)")
    if e2.max() > 1e-6:
        failures.append(f"float64 reference vs depth_norm_fp64 max {e2.max():.3g} (> 1e-6)")
    ed = np.abs(out32["disparity"].reshape(disp64.shape) - disp64)
    print(f"float32 reference vs disparity_fp64: max {ed.max():.3e} mean {ed.mean():.3e} "
          f"(original float32 run: mean 5.2e-4, max 1.8e-2)")

    print()
    if failures:
        print("FAIL:")
        for f in failures:
            print("  " + f)
        return 1
    print("PASS: all checks within tolerance")
    return 0


if __name__ == "__main__":
    sys.exit(main())
