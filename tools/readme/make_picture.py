#!/usr/bin/python3
"""README picture: the full-size Motorcycle left view, the bundled model's disparity as the CLI
computes it with no option but the two file names, and OpenCV StereoSGBM's, on one colour scale.

usage: PY tools/readme/make_picture.py [--build build] [--out docs/example_result.png]

Runs `BUILD/dvanet_cl LEFT RIGHT -o TMP` (bundled model, its own maxdisp) on the pair shipped with
python3-skimage (741x500, Middlebury 2014 quarter size), reads STEM_disp.pfm, runs StereoSGBM with
the parameters of tools/train/evaluate.py (64 disparities, invalid pixels filled from their row
neighbours), colours both with the turbo map over [0, max ground truth], and prints each one's EPE
and bad-2.0 over the pixels with ground truth. PY: a Python with numpy, OpenCV, PIL and torch
(tools/train/evaluate.py imports it), e.g. the training venv of tools/train/README.md.
"""
import argparse
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tools", "train"))
SK = "/usr/lib/python3/dist-packages/skimage/data"


def read_pfm(path):
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf"
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        d = np.fromfile(f, "<f4" if scale < 0 else ">f4").reshape(h, w)
    return d[::-1].astype(np.float32)


def colour(d, hi):
    g = np.clip(np.nan_to_num(d, nan=0, posinf=0) / hi * 255.0, 0, 255).astype(np.uint8)
    return cv2.applyColorMap(g, cv2.COLORMAP_TURBO)  # BGR


def label(img, text):
    out = img.copy()
    cv2.rectangle(out, (0, 0), (out.shape[1], 26), (0, 0, 0), -1)
    cv2.putText(out, text, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default=os.path.join(REPO, "build"))
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "example_result.png"))
    a = ap.parse_args()
    import evaluate as E  # noqa: E402
    left, right, gt = E.load_motorcycle_full()
    with tempfile.TemporaryDirectory() as t:
        lp, rp = os.path.join(t, "left.png"), os.path.join(t, "right.png")
        cv2.imwrite(lp, left[..., ::-1])
        cv2.imwrite(rp, right[..., ::-1])
        subprocess.run([os.path.join(a.build, "dvanet_cl"), lp, rp, "-o", t, "-q", "--no-color"], check=True)
        ours = read_pfm(os.path.join(t, "left_disp.pfm"))
    sg, _ = E.run_sgbm_n(left, right, 64)
    valid = np.isfinite(gt) & (gt > 0)
    hi = float(gt[valid].max())
    res = {}
    for name, d in (("dvanet-cl, bundled model", ours), ("StereoSGBM", sg)):
        e = np.abs(d[valid].astype(np.float64) - gt[valid])
        res[name] = (e.mean(), 100 * (e > 2).mean())
        print(f"{name}: EPE {e.mean():.3f} px, bad-2.0 {100 * (e > 2).mean():.2f} % over {valid.sum()} px")
    panels = [label(left[..., ::-1].copy(), "left view (741x500)")]
    for name, d in (("dvanet-cl, bundled model", ours), ("StereoSGBM", sg)):
        epe, b2 = res[name]
        panels.append(label(colour(d, hi), f"{name}: EPE {epe:.2f} px, bad-2 {b2:.1f} %"))
    pic = np.concatenate(panels, 1)
    pic = cv2.resize(pic, (pic.shape[1] * 2 // 3, pic.shape[0] * 2 // 3), interpolation=cv2.INTER_AREA)
    cv2.imwrite(a.out, pic, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {a.out} ({pic.shape[1]}x{pic.shape[0]}, {os.path.getsize(a.out) // 1024} KiB)")


if __name__ == "__main__":
    main()
