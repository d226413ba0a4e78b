#!/usr/bin/python3
"""Measures dvanet_cl's confidence, left-right check and scale on a Middlebury pair (README,
"Confidence, left-right check and scale"): runs the built dvanet_cl with its defaults (the bundled
model, its own maxdisp) plus one option at a time, reads the PFM outputs and prints a Markdown
table.

    /usr/bin/python3 tools/eval/stereo_features.py [--cli build/dvanet_cl] [--pair DIR] [--device N]

DIR holds im0.png, im1.png, disp0.pfm (inf = unknown) and optionally mask0nocc.png (255 visible,
128 occluded). EPE is over the pixels of known ground truth; "confident half" = the half of those
pixels with the highest confidence. The LR check's "removed" is the fraction of those pixels it
invalidates (PFM +inf), and the EPE is of what remains. Times are the network time dvanet_cl
prints ("... ms on DEVICE"), the best of --repeat runs after a warm-up run of each configuration
(the first run of a configuration may compile kernels).
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile

import numpy as np


def read_pfm(path: str) -> np.ndarray:
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind != b"Pf":
            raise ValueError(f"{path}: not a 1-channel PFM ({kind!r})")
        w, h = (int(v) for v in f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(w * h * 4), dtype="<f4" if scale < 0 else ">f4")
    if data.size != w * h:
        raise ValueError(f"{path}: {data.size} values for {w}x{h}")
    return np.flipud(data.reshape(h, w)).astype(np.float64)


def run_cli(cli: str, args: list[str]) -> float:
    r = subprocess.run([cli, *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"stereo_features: {' '.join([cli, *args])} failed ({r.returncode}): {r.stderr.strip()}")
    m = re.search(r", ([0-9.]+) ms on ", r.stdout)
    if not m:
        sys.exit(f"stereo_features: no time in the output of {cli}: {r.stdout!r}")
    return float(m.group(1))


def main() -> int:
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cli", default=os.path.join(root, "build", "dvanet_cl"))
    ap.add_argument("--pair", default=os.path.join(root, "tests", "data", "middlebury", "Motorcycle"))
    ap.add_argument("--device", default="0")
    ap.add_argument("--repeat", type=int, default=1, help="timed runs per configuration after the warm-up")
    a = ap.parse_args()
    np.seterr(invalid="ignore")  # inf - inf at pixels that are both unknown and invalid (never counted)

    gt = read_pfm(os.path.join(a.pair, "disp0.pfm"))
    known = np.isfinite(gt)
    mask_path = os.path.join(a.pair, "mask0nocc.png")
    occluded = None
    if os.path.exists(mask_path):
        import cv2

        m = cv2.imread(mask_path, cv2.IMREAD_UNCHANGED)
        occluded = m == 128
    left, right = os.path.join(a.pair, "im0.png"), os.path.join(a.pair, "im1.png")

    with tempfile.TemporaryDirectory() as tmp:
        def run(name: str, extra: list[str]):
            out = os.path.join(tmp, name)
            base = ["-d", a.device, "--no-color", "-o", out, left, right, *extra]
            run_cli(a.cli, base)  # warm-up (kernels compiled for this configuration)
            t = min(run_cli(a.cli, base) for _ in range(max(1, a.repeat)))
            disp = read_pfm(os.path.join(out, "im0_disp.pfm"))
            conf_path = os.path.join(out, "im0_conf.pfm")
            conf = read_pfm(conf_path) if os.path.exists(conf_path) else None
            return disp, conf, t

        rows = []
        d1, c1, t1 = run("s1", ["--confidence"])
        err = np.abs(d1 - gt)
        epe_all = err[known].mean()
        order = np.argsort(-c1[known], kind="stable")
        half = order[: order.size // 2]
        epe_conf = err[known][half].mean()
        epe_unconf = err[known][order[order.size // 2:]].mean()
        rows.append(("all pixels of known disparity (`--confidence`, scale 1)", f"{100.0:.1f} %", f"{epe_all:.2f}", f"{t1 / 1000:.1f} s"))
        rows.append(("the most confident half", "50.0 %", f"{epe_conf:.2f}", ""))
        rows.append(("the least confident half", "50.0 %", f"{epe_unconf:.2f}", ""))
        for px in ("1", "2"):
            d, _, t = run(f"lr{px}", ["--lr-check", px])
            kept = known & np.isfinite(d)
            removed = 1.0 - kept.sum() / known.sum()
            note = ""
            if occluded is not None:
                occ = occluded & known
                vis = known & ~occluded
                note = (f" (removes {100.0 * (1 - (kept & occ).sum() / occ.sum()):.1f} % of the occluded, "
                        f"{100.0 * (1 - (kept & vis).sum() / vis.sum()):.1f} % of the visible pixels)")
            rows.append((f"`--lr-check {px}`: what remains{note}", f"{100.0 * (1 - removed):.1f} %",
                         f"{np.abs(d - gt)[kept].mean():.2f}", f"{t / 1000:.1f} s"))
        d5, _, t5 = run("s05", ["--scale", "0.5"])
        rows.append(("`--scale 0.5`, all pixels of known disparity", "100.0 %", f"{np.abs(d5 - gt)[known].mean():.2f}",
                     f"{t5 / 1000:.1f} s"))

    print(f"{os.path.basename(os.path.normpath(a.pair))}, {gt.shape[1]}x{gt.shape[0]}, {known.sum()} pixels of known disparity")
    print()
    print("| pixels | share kept | EPE (px) | network time |")
    print("|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
