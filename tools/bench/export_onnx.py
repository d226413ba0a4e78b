#!/usr/bin/env python3
"""Exports the reference model (tools/reference/dvanet_ref.py) with given weights at a fixed size and
maxdisp to ONNX, for the ONNX Runtime and OpenVINO peers of bench/run_bench.sh.

  python export_onnx.py --weights W --size 256x512:192 --inputs pair.npz --out model.onnx \
      [--check-python PY] [--opset 17]

Inputs `left`, `right` (1,3,H,W) float32, normalized ((x/255 - 0.5)/0.5, RGB, H and W multiples of 32);
outputs `disparity`, `depth_norm` (1,H,W). The graph is traced with torch.onnx.export (the
TorchScript exporter; torch 1.13 from Debian or a current PyPI torch with dynamo=False).

--inputs: an .npz with `left` and `right` of that shape (tools/bench/bench_peer.py --make-inputs
writes one); the reference model runs on it in float32 and its disparity is saved as OUT.ref.npy.
--check-python: an interpreter with onnxruntime; it runs the exported file on the same inputs
(bench_peer.py --peer onnxruntime) and the export fails (exit 1, file removed) unless the two
disparities agree to mean <= 1.5e-3 px and max <= 0.06 px (about 2x the measured 7.0e-4 / 0.028 px
at 128x256/64 and 4.1e-4 / 0.029 px at 256x512/192, Debian torch 1.13 + ONNX Runtime 1.32).
Prints one JSON line.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reference"))
from dvanet_ref import DVANet  # noqa: E402

MEAN_TOL, MAX_TOL = 1.5e-3, 0.06  # px; measured 7.0e-4 / 0.028 (128x256/64), 4.1e-4 / 0.029 (256x512/192)


class _Wrap(torch.nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, left, right):
        disp, depth = self.net(left, right)
        return disp, depth


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", required=True)
    ap.add_argument("--size", required=True, help="HxW:maxdisp, H and W multiples of 32")
    ap.add_argument("--inputs", required=True, help=".npz with left, right (1,3,H,W) float32")
    ap.add_argument("--out", required=True)
    ap.add_argument("--opset", type=int, default=17)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--check-python", default="")
    a = ap.parse_args()
    try:
        hw, md = a.size.split(":")
        h, w = map(int, hw.split("x"))
        md = int(md)
    except ValueError:
        raise SystemExit(f"export_onnx.py: bad --size {a.size} (want HxW:maxdisp)")
    if h % 32 or w % 32 or md % 64:
        raise SystemExit(f"export_onnx.py: --size {a.size}: H, W must be multiples of 32 and maxdisp of 64")
    torch.set_num_threads(a.threads)
    inp = np.load(a.inputs)
    left, right = (torch.from_numpy(np.ascontiguousarray(inp[k], dtype=np.float32)) for k in ("left", "right"))
    if tuple(left.shape) != (1, 3, h, w) or tuple(right.shape) != (1, 3, h, w):
        raise SystemExit(f"export_onnx.py: {a.inputs}: left/right are {tuple(left.shape)}/{tuple(right.shape)}, "
                         f"want (1, 3, {h}, {w})")
    net = DVANet(md)
    net.load_state_dict(torch.load(a.weights, map_location="cpu"), strict=True)
    net.eval()
    model = _Wrap(net).eval()
    with torch.inference_mode():
        ref = model(left, right)[0].numpy()
    np.save(a.out + ".ref.npy", ref)
    t0 = time.perf_counter()
    kw = {}
    if "dynamo" in torch.onnx.export.__code__.co_varnames:
        kw["dynamo"] = False
    tmp = a.out + ".part"
    with torch.no_grad():
        torch.onnx.export(model, (left, right), tmp, input_names=["left", "right"],
                          output_names=["disparity", "depth_norm"], opset_version=a.opset, do_constant_folding=True, **kw)
    os.replace(tmp, a.out)
    res = {"onnx": a.out, "torch": torch.__version__, "opset": a.opset, "height": h, "width": w, "maxdisp": md,
           "export_s": time.perf_counter() - t0, "bytes": os.path.getsize(a.out)}
    if a.check_python:
        with tempfile.TemporaryDirectory() as td:
            got_path = os.path.join(td, "disp.npy")
            cmd = [a.check_python, os.path.join(HERE, "bench_peer.py"), "--peer", "onnxruntime", "--onnx", a.out,
                   "--inputs", a.inputs, "--runs", "0", "--threads", str(a.threads), "--save-disparity", got_path]
            r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            if r.returncode != 0 or not os.path.exists(got_path):
                os.remove(a.out)
                raise SystemExit(f"export_onnx.py: check with {a.check_python} failed: {r.stderr.strip()[-400:]}")
            got = np.load(got_path)
        err = np.abs(got.astype(np.float64) - ref.astype(np.float64))
        res.update(check_mean_px=float(err.mean()), check_max_px=float(err.max()), check_tol=[MEAN_TOL, MAX_TOL])
        if not (err.mean() <= MEAN_TOL and err.max() <= MAX_TOL):
            os.remove(a.out)
            raise SystemExit(f"export_onnx.py: {a.out}: ONNX Runtime's disparity differs from the reference's by "
                             f"mean {err.mean():.3g} / max {err.max():.3g} px (limits {MEAN_TOL} / {MAX_TOL})")
    print(json.dumps(res), flush=True)


if __name__ == "__main__":
    main()
