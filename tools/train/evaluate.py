"""Evaluation helpers shared by train.py and finish.py.

* Motorcycle (Middlebury 2014, as shipped by python3-skimage, 741x500, inf = unknown):
  images resized to 370x250 with PIL bilinear (exactly as shared/official_fixture was made);
  GT disparity resampled at the same pixel centres (bilinear where all 4 neighbours are known,
  else invalid) and multiplied by the horizontal scale 370/741 = 0.49933 (the nominal "x0.5";
  the difference is < 0.04 px at the largest disparity).  Network input padded to a multiple of
  32 on the TOP rows and RIGHT columns with -1 (docs/design.md, "Padding and cropping"), output cropped back.
* Metrics over valid pixels 0.1 < d_gt < maxdisp (the original evaluation's rule): EPE,
  bad-2.0 and bad-4.0 (% of pixels with |error| > 2 / 4 px).
* OpenCV baselines StereoSGBM / StereoBM with the parameters in SGBM_PARAMS / BM_PARAMS; their
  invalid pixels (no match, negative output) are filled from the nearest valid pixels on the same
  row (minimum of the left and right neighbour, as the KITTI devkit interpolates), density is
  reported next to the metrics.
"""
from __future__ import annotations

import os
import sys
from typing import Dict, List

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tools", "reference"))
sys.path.insert(0, os.path.join(REPO, "tools", "synth"))

# The same folder as the training photographs (synth.photo_dir(): $DVANET_SYNTH_PHOTOS, else
# Debian's python3-skimage data); evaluation only, never a texture (synth.EXCLUDED).
SKDATA = os.environ.get("DVANET_SYNTH_PHOTOS") or "/usr/lib/python3/dist-packages/skimage/data"
MOTO_SIZE = (370, 250)  # (W, H)

SGBM_PARAMS = dict(minDisparity=0, numDisparities=64, blockSize=5, P1=8 * 3 * 5 * 5,
                   P2=32 * 3 * 5 * 5, disp12MaxDiff=1, preFilterCap=63, uniquenessRatio=10,
                   speckleWindowSize=100, speckleRange=2, mode="MODE_SGBM_3WAY")
BM_PARAMS = dict(numDisparities=64, blockSize=11, preFilterCap=31, textureThreshold=10,
                 uniquenessRatio=15, speckleWindowSize=100, speckleRange=2, disp12MaxDiff=1)


def load_motorcycle():
    from PIL import Image
    Wn, Hn = MOTO_SIZE
    L = Image.open(os.path.join(SKDATA, "motorcycle_left.png")).convert("RGB")
    R = Image.open(os.path.join(SKDATA, "motorcycle_right.png")).convert("RGB")
    W0, H0 = L.size
    left = np.asarray(L.resize((Wn, Hn), Image.BILINEAR))
    right = np.asarray(R.resize((Wn, Hn), Image.BILINEAR))
    gt = np.load(os.path.join(SKDATA, "motorcycle_disp.npz"))["arr_0"].astype(np.float64)
    sx, sy = W0 / Wn, H0 / Hn
    xs = (np.arange(Wn) + 0.5) * sx - 0.5
    ys = (np.arange(Hn) + 0.5) * sy - 0.5
    X, Y = np.meshgrid(xs, ys)
    x0 = np.clip(np.floor(X).astype(int), 0, W0 - 2)
    y0 = np.clip(np.floor(Y).astype(int), 0, H0 - 2)
    fx, fy = X - x0, Y - y0
    g00, g01 = gt[y0, x0], gt[y0, x0 + 1]
    g10, g11 = gt[y0 + 1, x0], gt[y0 + 1, x0 + 1]
    ok = np.isfinite(g00) & np.isfinite(g01) & np.isfinite(g10) & np.isfinite(g11)
    with np.errstate(invalid="ignore"):
        g = (g00 * (1 - fx) + g01 * fx) * (1 - fy) + (g10 * (1 - fx) + g11 * fx) * fy
    g = np.where(ok, g * (Wn / W0), np.inf).astype(np.float32)
    return left, right, g


def load_motorcycle_full():
    """The pair at its shipped size (741x500, the quarter-size Middlebury 2014 images), GT as is
    (inf = unknown)."""
    from PIL import Image
    left = np.asarray(Image.open(os.path.join(SKDATA, "motorcycle_left.png")).convert("RGB"))
    right = np.asarray(Image.open(os.path.join(SKDATA, "motorcycle_right.png")).convert("RGB"))
    gt = np.load(os.path.join(SKDATA, "motorcycle_disp.npz"))["arr_0"].astype(np.float32)
    return left, right, gt


def run_sgbm_n(left, right, ndisp: int):
    """StereoSGBM with SGBM_PARAMS but numDisparities = ndisp (densified as run_sgbm)."""
    import cv2
    p = dict(SGBM_PARAMS, numDisparities=ndisp)
    p["mode"] = getattr(cv2, "STEREO_SGBM_" + p["mode"])
    d = cv2.StereoSGBM_create(**p).compute(left[..., ::-1].copy(), right[..., ::-1].copy())
    d = d.astype(np.float32) / 16.0
    inv = d < 0
    return fill_invalid(d, inv), float(1 - inv.mean())


def metrics(pred: np.ndarray, gt: np.ndarray, maxdisp: int, mask=None) -> Dict[str, float]:
    valid = np.isfinite(gt) & (gt > 0.1) & (gt < maxdisp)
    if mask is not None:
        valid &= mask
    if not valid.any():
        return {"epe": float("nan"), "bad2": float("nan"), "bad4": float("nan"), "n": 0}
    e = np.abs(pred[valid].astype(np.float64) - gt[valid])
    return {"epe": float(e.mean()), "bad1": float(100 * (e > 1).mean()),
            "bad2": float(100 * (e > 2).mean()), "bad4": float(100 * (e > 4).mean()),
            "n": int(valid.sum())}


def predict(model, left_u8: np.ndarray, right_u8: np.ndarray):
    import dvanet_ref as ref
    was_training = model.training
    model.eval()
    with torch.no_grad():
        disp, depth = ref.run_padded(model, left_u8, right_u8, 32)
    model.train(was_training)
    return disp, depth


def eval_motorcycle(model, maxdisp: int, moto=None) -> Dict[str, float]:
    left, right, gt = moto if moto is not None else load_motorcycle()
    disp, _ = predict(model, left, right)
    m = metrics(disp, gt, maxdisp)
    return m, disp


def eval_heldout(model, samples: List[dict], maxdisp: int, batch: int = 4):
    """EPE etc. over all pixels and over non-occluded pixels, pooled over the set."""
    import dvanet_ref as ref
    was_training = model.training
    model.eval()
    preds = []
    with torch.no_grad():
        for i in range(0, len(samples), batch):
            chunk = samples[i:i + batch]
            L = torch.cat([ref.normalize_uint8_rgb(s["left"]) for s in chunk])
            R = torch.cat([ref.normalize_uint8_rgb(s["right"]) for s in chunk])
            d, _ = model(L, R)
            preds.extend(list(d.numpy()))
    model.train(was_training)
    P = np.stack(preds)
    G = np.stack([s["disp"] for s in samples])
    N = np.stack([s["noc"] for s in samples])
    out = {"all": metrics(P, G, maxdisp), "noc": metrics(P, G, maxdisp, N)}
    return out, P


def fill_invalid(d: np.ndarray, invalid: np.ndarray) -> np.ndarray:
    """Fill invalid pixels with min(nearest valid to the left, nearest valid to the right)."""
    out = d.astype(np.float32).copy()
    H, W = d.shape
    for y in range(H):
        row, bad = out[y], invalid[y]
        if bad.all():
            row[:] = 0
            continue
        idx = np.arange(W)
        good = np.where(~bad, idx, -1)
        left_i = np.maximum.accumulate(good)
        goodr = np.where(~bad, idx, W)
        right_i = np.minimum.accumulate(goodr[::-1])[::-1]
        lv = np.where(left_i >= 0, row[np.clip(left_i, 0, W - 1)], np.inf)
        rv = np.where(right_i < W, row[np.clip(right_i, 0, W - 1)], np.inf)
        row[bad] = np.minimum(lv, rv)[bad]
    return out


def run_sgbm(left: np.ndarray, right: np.ndarray):
    import cv2
    p = dict(SGBM_PARAMS)
    p["mode"] = getattr(cv2, "STEREO_SGBM_" + p["mode"])
    s = cv2.StereoSGBM_create(**p)
    d = s.compute(left[..., ::-1].copy(), right[..., ::-1].copy()).astype(np.float32) / 16.0
    inv = d < 0
    return fill_invalid(d, inv), float(1 - inv.mean())


def run_bm(left: np.ndarray, right: np.ndarray):
    import cv2
    gl = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
    gr = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    s = cv2.StereoBM_create(numDisparities=BM_PARAMS["numDisparities"],
                            blockSize=BM_PARAMS["blockSize"])
    s.setPreFilterCap(BM_PARAMS["preFilterCap"])
    s.setTextureThreshold(BM_PARAMS["textureThreshold"])
    s.setUniquenessRatio(BM_PARAMS["uniquenessRatio"])
    s.setSpeckleWindowSize(BM_PARAMS["speckleWindowSize"])
    s.setSpeckleRange(BM_PARAMS["speckleRange"])
    s.setDisp12MaxDiff(BM_PARAMS["disp12MaxDiff"])
    d = s.compute(gl, gr).astype(np.float32) / 16.0
    inv = d < 0
    return fill_invalid(d, inv), float(1 - inv.mean())
