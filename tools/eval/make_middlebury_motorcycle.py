#!/usr/bin/python3
"""Converts scikit-image's copy of the Middlebury 2014 Motorcycle pair into the Middlebury 2014
layout that `dvanet_eval --dataset middlebury` reads: tests/data/middlebury/Motorcycle/.

usage: /usr/bin/python3 tools/eval/make_middlebury_motorcycle.py [--out DIR]

Source: /usr/lib/python3/dist-packages/skimage/data/motorcycle_{left,right}.png and
motorcycle_disp.npz: the default-exposure images of the benchmark downsampled 4x (local mean) by
scikit-image, with the ground-truth disparity of that resolution (NaN where unknown) and its
calibration (f 994.978 px, principal point 311.193 / 254.877, doffs 31.086 px, baseline 193.001 mm).

Writes:
  im0.png, im1.png   left / right view (8-bit RGB, PNG compression level 9)
  disp0.pfm          left disparity, float32 PFM (bottom-to-top rows), +inf where unknown
  calib.txt          cam0, cam1 (cx shifted by doffs), doffs, baseline, width, height, ndisp=80,
                     isint=0, vmin, vmax (floor / ceil of the known disparities)
  mask0nocc.png      DERIVED here, not the benchmark's file: 255 = known and visible in the right
                     view, 128 = known but occluded, 0 = unknown. The benchmark builds its mask from
                     both views' ground truth; only the left one is available, so visibility is
                     decided by forward-warping the left disparities into the right view with a
                     z-buffer (a pixel is occluded when a pixel of larger disparity, more than 1 px
                     larger, lands on the same right-view position, or when it lands outside the
                     right image).
"""
import argparse
import os
import sys

import cv2
import numpy as np

SRC = "/usr/lib/python3/dist-packages/skimage/data"
HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))

F, CX, CY, DOFFS, BASELINE, NDISP = 994.978, 311.193, 254.877, 31.086, 193.001, 80


def write_pfm(path, a):
    a = np.asarray(a, dtype="<f4")
    h, w = a.shape
    with open(path, "wb") as f:
        f.write(b"Pf\n%d %d\n-1\n" % (w, h))  # negative scale: little-endian
        f.write(np.ascontiguousarray(a[::-1]).tobytes())


def occlusion_mask(d):
    """255 visible, 128 occluded, 0 unknown (see the module docstring)."""
    h, w = d.shape
    known = np.isfinite(d)
    mask = np.where(known, 255, 0).astype(np.uint8)
    for y in range(h):
        row = d[y]
        zbuf = np.full(w, -np.inf)
        # splat each pair of neighbouring known pixels of similar disparity as an interval of the
        # right view, so that a slanted foreground surface leaves no gaps in the z-buffer
        for x in range(w):
            if not known[y, x]:
                continue
            u0 = x - row[x]
            u1 = u0
            dmax = row[x]
            if x + 1 < w and known[y, x + 1] and abs(row[x + 1] - row[x]) < 1.0:
                u1 = x + 1 - row[x + 1]
                dmax = max(dmax, row[x + 1])
            lo, hi = int(np.floor(min(u0, u1) + 0.5)), int(np.floor(max(u0, u1) + 0.5))
            lo, hi = max(lo, 0), min(hi, w - 1)
            if lo <= hi:
                zbuf[lo:hi + 1] = np.maximum(zbuf[lo:hi + 1], dmax)
        for x in range(w):
            if not known[y, x]:
                continue
            u = int(np.floor(x - row[x] + 0.5))
            if u < 0 or u >= w or row[x] < zbuf[u] - 1.0:
                mask[y, x] = 128
    return mask


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(REPO, "tests", "data", "middlebury", "Motorcycle"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)

    left = cv2.imread(os.path.join(SRC, "motorcycle_left.png"), cv2.IMREAD_COLOR)
    right = cv2.imread(os.path.join(SRC, "motorcycle_right.png"), cv2.IMREAD_COLOR)
    disp = np.load(os.path.join(SRC, "motorcycle_disp.npz"))["arr_0"].astype(np.float32)
    h, w = disp.shape
    assert left.shape[:2] == (h, w) and right.shape[:2] == (h, w)
    disp[~np.isfinite(disp)] = np.inf

    png = [cv2.IMWRITE_PNG_COMPRESSION, 9]
    cv2.imwrite(os.path.join(a.out, "im0.png"), left, png)
    cv2.imwrite(os.path.join(a.out, "im1.png"), right, png)
    write_pfm(os.path.join(a.out, "disp0.pfm"), disp)
    known = disp[np.isfinite(disp)]
    vmin, vmax = int(np.floor(known.min())), int(np.ceil(known.max()))
    with open(os.path.join(a.out, "calib.txt"), "w") as f:
        f.write("cam0=[%g 0 %g; 0 %g %g; 0 0 1]\n" % (F, CX, F, CY))
        f.write("cam1=[%g 0 %g; 0 %g %g; 0 0 1]\n" % (F, CX + DOFFS, F, CY))
        f.write("doffs=%g\nbaseline=%g\nwidth=%d\nheight=%d\nndisp=%d\nisint=0\nvmin=%d\nvmax=%d\n" %
                (DOFFS, BASELINE, w, h, NDISP, vmin, vmax))
    m = occlusion_mask(disp)
    cv2.imwrite(os.path.join(a.out, "mask0nocc.png"), m, png)
    print("wrote %s: %dx%d, disparity %.3f..%.3f (%d unknown), mask: %d visible, %d occluded" %
          (a.out, w, h, known.min(), known.max(), int((~np.isfinite(disp)).sum()), int((m == 255).sum()),
           int((m == 128).sum())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
