#!/usr/bin/python3
"""numpy implementation of the paper's metrics (docs/design.md, "Metrics"), used to cross-check the
C++ library (include/dvanet/metrics.hpp): it writes random test cases and their expected figures
under tests/data/metrics/, which tests/test_metrics.cpp compares to 1e-9 relative.

usage: /usr/bin/python3 tools/eval/wrde_numpy.py [--out DIR]     (default tests/data/metrics)
       /usr/bin/python3 tools/eval/wrde_numpy.py --selftest      (hand-checked small cases)

Written from the metric's definition (docs/design.md, "WRDE"), bin by bin (one boolean mask per bin), so
that it shares no code path with the C++ version (which bins each pixel with a binary search).

Per case directory:
  est.npy, gt.npy      float32 (N, H, W) disparities (gt 0 = invalid)
  params.txt           key=value: focal baseline doffs zmin zmax res min_images min_pixels
                       border max_disp
  curve.npy            float64 (n_bins, 6): z_lo, z_hi, z_centre, rel_err (percent, NaN when no
                       image), images, kept (0/1)
  expected.txt         key=value (repr, full precision): wrde near medium far kept_bins, and the
                       disparity metrics averaged over images (epe bad1 bad2 bad3 bad4 d1) and pooled
                       over all pixels (pooled_epe ... pooled_d1), valid_pixels
Everything is seeded; rerunning reproduces the files byte for byte.
"""
import argparse
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))


def bin_edges(zmin, zmax, res):
    n = int((zmax - zmin) / res)
    return np.linspace(zmin, zmin + n * res, n + 1)


def wrde_per_image(est, gt, cfg, edges):
    """(sum of per-image bin means, counts) contributions of one image: arrays of n_bins."""
    n = len(edges) - 1
    H, W = gt.shape
    bw, bh = int(cfg["border"] * W), int(cfg["border"] * H)
    contrib = np.zeros(n)
    used = np.zeros(n, dtype=np.int64)
    if cfg["border"] > 0:
        # Python slicing a[b:-b]: empty when b == 0, exactly as the original evaluation.
        est = est[bh:-bh, bw:-bw] if bh > 0 and bw > 0 else est[0:0, 0:0]
        gt = gt[bh:-bh, bw:-bw] if bh > 0 and bw > 0 else gt[0:0, 0:0]
    # the threshold compares in float32 like the original's float tensors (0.1f is not > 0.1)
    valid = np.isfinite(gt) & (gt > np.float32(cfg["min_disp"]))
    est = est.astype(np.float64)
    gt = gt.astype(np.float64)
    fb = cfg["focal"] * cfg["baseline"]
    z_gt = np.zeros_like(gt)
    z_gt[valid] = fb / (gt[valid] + cfg["doffs"])
    with np.errstate(divide="ignore", invalid="ignore"):
        z_est = fb / (est + cfg["doffs"])
        rel = np.abs(z_est - z_gt) / z_gt
    for i in range(n):
        m = valid & (z_gt > edges[i]) & (z_gt <= edges[i + 1])
        if m.sum() > cfg["min_pixels"]:
            contrib[i] = rel[m].mean()
            used[i] = 1
    return contrib, used


def wrde(ests, gts, cfg):
    edges = bin_edges(cfg["zmin"], cfg["zmax"], cfg["res"])
    n = len(edges) - 1
    s = np.zeros(n)
    c = np.zeros(n, dtype=np.int64)
    for e, g in zip(ests, gts):
        a, b = wrde_per_image(e, g, cfg, edges)
        s += a
        c += b
    kept = c >= cfg["min_images"]
    with np.errstate(divide="ignore", invalid="ignore"):
        rel_all = np.where(c > 0, 100.0 * s / np.maximum(c, 1), np.nan)
    rel = rel_all[kept]
    nk = len(rel)
    per = nk // 3
    w = np.full(nk, 3.0)
    w[:per] = 1.0
    w[per:2 * per] = 2.0
    out = {"kept_bins": nk}
    if nk == 0:
        out.update(wrde=math.nan, near=math.nan, medium=math.nan, far=math.nan)
    else:
        w = w / w.sum()
        out["wrde"] = float(np.sum(w * rel))
        segs = [rel[:per], rel[per:2 * per], rel[2 * per:]]
        for name, seg in zip(("near", "medium", "far"), segs):
            out[name] = float(seg.mean()) if len(seg) else math.nan
    curve = np.stack([edges[:-1], edges[1:], 0.5 * (edges[:-1] + edges[1:]), rel_all, c.astype(np.float64),
                      kept.astype(np.float64)], axis=1)
    return out, curve


def disparity_metrics(ests, gts, max_disp):
    keys = ("epe", "bad1", "bad2", "bad3", "bad4", "d1")
    per_image = []
    pooled_err, pooled_gt = [], []
    for e, g in zip(ests, gts):
        m = np.isfinite(g) & (g > np.float32(0.1)) & (g < np.float32(max_disp))  # float32 compares
        e = e.astype(np.float64)
        g = g.astype(np.float64)
        if not m.any():
            continue
        err = np.abs(e[m] - g[m])
        pooled_err.append(err)
        pooled_gt.append(g[m])
        per_image.append(figures(err, g[m]))
    out = {}
    for i, k in enumerate(keys):
        out[k] = float(np.mean([p[i] for p in per_image])) if per_image else math.nan
    err = np.concatenate(pooled_err) if pooled_err else np.zeros(0)
    g = np.concatenate(pooled_gt) if pooled_gt else np.zeros(0)
    pooled = figures(err, g) if len(err) else [math.nan] * 6
    for i, k in enumerate(keys):
        out["pooled_" + k] = float(pooled[i])
    out["valid_pixels"] = int(len(err))
    return out


def figures(err, g):
    return [err.mean(), (err > 1).mean(), (err > 2).mean(), (err > 3).mean(), (err > 4).mean(),
            ((err > 3) & (err > 0.05 * np.abs(g))).mean()]


# ----------------------------------------------------------------------------------------------
# random cases
# ----------------------------------------------------------------------------------------------

def make_case(rng, n_img, H, W, cfg, z_lo, z_hi, invalid=0.1, outliers=0.05, negatives=0.0, vary=True):
    fb = cfg["focal"] * cfg["baseline"]
    ests, gts = [], []
    for k in range(n_img):
        # each image covers its own depth sub-range, so the bins collect different image counts
        if vary:
            a = z_lo + (z_hi - z_lo) * rng.uniform(0.0, 0.3)
            b = z_hi - (z_hi - z_lo) * rng.uniform(0.0, 0.5)
        else:
            a, b = z_lo, z_hi
        # depth skewed towards near (like real scenes), so far bins are sparse
        z = a + (b - a) * rng.power(0.7, size=(H, W))
        d = fb / z - cfg["doffs"]
        gt = d.astype(np.float32)
        gt[rng.random((H, W)) < invalid] = 0.0
        noise = rng.normal(0.0, 0.3 + 0.2 * k / n_img, size=(H, W))
        out = rng.random((H, W)) < outliers
        noise[out] += rng.uniform(-15, 15, size=out.sum())
        est = (d + noise).astype(np.float32)
        if negatives > 0:
            neg = rng.random((H, W)) < negatives
            est[neg] = -rng.uniform(0.5, 5.0, size=neg.sum()).astype(np.float32)
        ests.append(est)
        gts.append(gt)
    return np.stack(ests), np.stack(gts)


CASES = [
    # name, seed, n_img, H, W, cfg, z range of the data, extra
    ("kitti_like", 1, 12, 24, 40,
     dict(focal=719.0, baseline=0.537, doffs=0.0, zmin=7.0, zmax=50.0, res=2.15, min_images=10, min_pixels=10,
          border=0.05, max_disp=192.0), (5.0, 55.0), dict(negatives=0.01)),
    ("middlebury_like", 2, 10, 20, 30,
     dict(focal=994.978, baseline=193.001, doffs=31.086, zmin=1500.0, zmax=5000.0, res=175.0, min_images=4,
          min_pixels=10, border=0.05, max_disp=80.0), (1400.0, 5200.0), dict()),
    ("few_bins", 3, 10, 20, 20,
     dict(focal=1001.46, baseline=0.1188, doffs=0.0, zmin=2.0, zmax=8.0, res=0.15, min_images=10, min_pixels=10,
          border=0.05, max_disp=64.0), (2.0, 2.3), dict(vary=False)),
]


def write_case(out_dir, name, seed, n_img, H, W, cfg, zr, extra):
    rng = np.random.default_rng(seed)
    cfg = dict(cfg, min_disp=0.1)
    est, gt = make_case(rng, n_img, H, W, cfg, zr[0], zr[1], **extra)
    res, curve = wrde(est, gt, cfg)
    dm = disparity_metrics(est, gt, cfg["max_disp"])
    d = os.path.join(out_dir, name)
    os.makedirs(d, exist_ok=True)
    np.save(os.path.join(d, "est.npy"), est)
    np.save(os.path.join(d, "gt.npy"), gt)
    np.save(os.path.join(d, "curve.npy"), curve)
    with open(os.path.join(d, "params.txt"), "w") as f:
        for k in ("focal", "baseline", "doffs", "zmin", "zmax", "res", "min_images", "min_pixels", "border",
                  "max_disp"):
            f.write("%s=%r\n" % (k, cfg[k]))
    with open(os.path.join(d, "expected.txt"), "w") as f:
        for k, v in list(res.items()) + list(dm.items()):
            f.write("%s=%r\n" % (k, v))
    print("%s: %d images %dx%d, %d bins, %d kept, WRDE %.6f %%, EPE %.6f" %
          (name, n_img, W, H, len(curve), res["kept_bins"], res["wrde"], dm["epe"]))


def selftest():
    # 20x20 image, border int(0.05*20) = 1 -> the inner 18x18 = 324 pixels count.
    # focal*baseline = 100, doffs 0: d_gt = 10 -> z_gt = 10 for every pixel.
    cfg = dict(focal=100.0, baseline=1.0, doffs=0.0, zmin=0.0, zmax=30.0, res=10.0, min_images=1, min_pixels=10,
               border=0.05, max_disp=192.0, min_disp=0.1)
    gt = np.full((20, 20), 10.0, np.float32)
    est = np.full((20, 20), 8.0, np.float32)  # z_est = 12.5 -> rel err 0.25
    r, curve = wrde([est], [gt], cfg)
    # z = 10 lies in bin (0, 10] (the upper edge is inclusive): bin 0 only, 1 kept bin -> far segment.
    assert r["kept_bins"] == 1 and abs(r["wrde"] - 25.0) < 1e-12, r
    assert math.isnan(r["near"]) and math.isnan(r["medium"]) and abs(r["far"] - 25.0) < 1e-12
    r, _ = wrde([est], [gt], dict(cfg, min_images=2))
    assert r["kept_bins"] == 0 and math.isnan(r["wrde"])
    print("selftest ok")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(REPO, "tests", "data", "metrics"))
    ap.add_argument("--selftest", action="store_true")
    a = ap.parse_args()
    if a.selftest:
        selftest()
        return 0
    for case in CASES:
        write_case(a.out, *case)
    return 0


if __name__ == "__main__":
    sys.exit(main())
