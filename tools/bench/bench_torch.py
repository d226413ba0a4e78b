#!/usr/bin/env python3
"""PyTorch CPU peer of dvanet_bench: the reference model (tools/reference) at the same sizes, on the
same pair, same thread count, torch.inference_mode(); median of N runs after a warm-up, and the
process's peak resident memory growth during the runs (VmHWM).

  python bench_torch.py --weights W --image examples/motorcycle_pair.png --size 256x512:192 --runs 5 --threads 2
Prints one JSON line per size.
"""
import argparse
import json
import os
import statistics
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "reference"))
from dvanet_ref import DVANet  # noqa: E402


def vm_hwm_kib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    return 0


def load_pair(path, h, w):
    import cv2

    pair = cv2.imread(path, cv2.IMREAD_COLOR)
    if pair is None or pair.shape[1] % 2:
        raise SystemExit(f"cannot read side-by-side pair {path}")
    half = pair.shape[1] // 2
    out = []
    for img in (pair[:, :half], pair[:, half:]):
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        rgb = img[:, :, ::-1].astype(np.float32) / 255.0
        t = torch.from_numpy(((rgb - 0.5) / 0.5).transpose(2, 0, 1).copy())[None]
        out.append(t)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", required=True)
    ap.add_argument("--image", default="examples/motorcycle_pair.png")
    ap.add_argument("--size", action="append", default=[])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    sd = torch.load(a.weights, map_location="cpu")
    for s in a.size or ["256x512:192"]:
        hw, md = s.split(":")
        h, w = map(int, hw.split("x"))
        md = int(md)
        ph, pw = (h + 31) // 32 * 32, (w + 31) // 32 * 32
        model = DVANet(md)
        model.load_state_dict(sd, strict=True)
        model.eval()
        left, right = load_pair(a.image, ph, pw)
        with torch.inference_mode():
            model(left, right)  # warm-up
            base = vm_hwm_kib()
            times = []
            for _ in range(a.runs):
                t0 = time.perf_counter()
                model(left, right)
                times.append((time.perf_counter() - t0) * 1e3)
        print(json.dumps({"height": h, "width": w, "maxdisp": md, "median_ms": statistics.median(times),
                          "runs": a.runs, "threads": a.threads, "torch": torch.__version__,
                          "peak_rss_mib": vm_hwm_kib() / 1024.0, "rss_growth_mib": (vm_hwm_kib() - base) / 1024.0,
                          "mkldnn": torch.backends.mkldnn.is_available()}), flush=True)


if __name__ == "__main__":
    main()
