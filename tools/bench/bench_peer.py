#!/usr/bin/env python3
"""One peer of dvanet_bench (bench/run_bench.sh): times the DVANet reference network in another
runtime on the same inputs at the same thread count, and measures its disparity against the float64
answer of a committed fixture.

  python bench_peer.py --make-inputs pair.npz --size 256x512:192 [--image examples/motorcycle_pair.png]
  python bench_peer.py --make-inputs fix.npz --fixture tests/data/e2e/official
  python bench_peer.py --peer P --inputs pair.npz [--onnx M.onnx | --weights W] --runs 5 --threads 2 \
      [--fixture DIR --fixture-inputs fix.npz --fixture-onnx F.onnx] [--save-disparity out.npy]

Peers (--peer): `openvino-f32` (OpenVINO CPU, INFERENCE_PRECISION_HINT=f32), `openvino` (its default
precision: bf16 on CPUs with AMX/AVX512-BF16), `onnxruntime` (CPU execution provider), `torch` (the
reference model itself, tools/reference/dvanet_ref.py, in whatever torch this interpreter has).
Every peer: intra-op threads = --threads, one stream, one warm-up run, then the median of --runs
(0: one run, no timing). The pair inputs are the bundled pair resized (cv2.INTER_AREA, as
dvanet_bench) to H x W, normalized as the reference; sizes must be multiples of 32 (no padding).
Accuracy: the same peer at the fixture's size (for ONNX peers a second export, --fixture-onnx) on
the fixture's own float32 inputs, |disparity - disparity_fp64| mean / max in px.
Prints one JSON line; a failure prints {"peer": P, "error": "..."} and exits 1.
"""
import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def parse_size(s):
    hw, md = s.split(":")
    h, w = map(int, hw.split("x"))
    return h, w, int(md)


def make_inputs(a):
    if a.fixture:
        left = np.load(os.path.join(a.fixture, "input_left.npy")).astype(np.float32)
        right = np.load(os.path.join(a.fixture, "input_right.npy")).astype(np.float32)
    else:
        import cv2

        h, w, _ = parse_size(a.size)
        if h % 32 or w % 32:
            raise SystemExit(f"bench_peer.py: --size {a.size}: H and W must be multiples of 32")
        pair = cv2.imread(a.image, cv2.IMREAD_COLOR)
        if pair is None or pair.shape[1] % 2:
            raise SystemExit(f"bench_peer.py: cannot read side-by-side pair {a.image}")
        half = pair.shape[1] // 2
        views = []
        for img in (pair[:, :half], pair[:, half:]):
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            rgb = img[:, :, ::-1].astype(np.float32) / np.float32(255.0)
            views.append(((rgb - np.float32(0.5)) / np.float32(0.5)).transpose(2, 0, 1)[None].copy())
        left, right = views
    np.savez(a.make_inputs, left=left, right=right)
    print(json.dumps({"inputs": a.make_inputs, "shape": list(left.shape)}))


def vm_hwm_mib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


class Runner:
    """run(left, right) -> disparity (1,H,W) float32 numpy."""

    def __init__(self, peer, threads, onnx=None, weights=None, maxdisp=None):
        self.peer = peer
        if peer in ("openvino", "openvino-f32"):
            import openvino as ov

            core = ov.Core()
            cfg = {"INFERENCE_NUM_THREADS": str(threads), "NUM_STREAMS": "1", "PERFORMANCE_HINT": "LATENCY"}
            if peer == "openvino-f32":
                cfg["INFERENCE_PRECISION_HINT"] = "f32"
            self.compiled = core.compile_model(core.read_model(onnx), "CPU", cfg)
            self.req = self.compiled.create_infer_request()
            self.version = f"OpenVINO {ov.__version__.split('-')[0]}"
            prec = str(self.compiled.get_property("INFERENCE_PRECISION_HINT"))  # "<Type: 'bfloat16'>"
            self.precision = prec.split("'")[1] if prec.count("'") == 2 else prec
            out = self.compiled.output("disparity")

            def run(l, r):
                self.req.infer({"left": l, "right": r})
                return np.array(self.req.get_tensor(out).data)

            self.run = run
        elif peer == "onnxruntime":
            import onnxruntime as ort

            so = ort.SessionOptions()
            so.intra_op_num_threads = threads
            so.inter_op_num_threads = 1
            so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
            so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            sess = ort.InferenceSession(onnx, so, providers=["CPUExecutionProvider"])
            self.version = f"ONNX Runtime {ort.__version__}"
            self.precision = "f32"
            self.run = lambda l, r: sess.run(["disparity"], {"left": l, "right": r})[0]
        elif peer == "torch":
            import torch

            sys.path.insert(0, os.path.join(HERE, "..", "reference"))
            from dvanet_ref import DVANet

            torch.set_num_threads(threads)
            net = DVANet(maxdisp)
            net.load_state_dict(torch.load(weights, map_location="cpu"), strict=True)
            net.eval()
            self.version = f"PyTorch {torch.__version__}"
            self.precision = "f32"

            def run(l, r):
                with torch.inference_mode():
                    return net(torch.from_numpy(l), torch.from_numpy(r))[0].numpy()

            self.run = run
        else:
            raise ValueError(f"unknown --peer {peer} (openvino-f32, openvino, onnxruntime, torch)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--make-inputs", default="")
    ap.add_argument("--image", default="examples/motorcycle_pair.png")
    ap.add_argument("--size", default="256x512:192")
    ap.add_argument("--peer", default="")
    ap.add_argument("--inputs", default="")
    ap.add_argument("--onnx", default="")
    ap.add_argument("--weights", default="")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--fixture", default="")
    ap.add_argument("--fixture-inputs", default="")
    ap.add_argument("--fixture-onnx", default="")
    ap.add_argument("--save-disparity", default="")
    a = ap.parse_args()
    if a.make_inputs:
        return make_inputs(a)
    res = {"peer": a.peer}
    try:
        inp = np.load(a.inputs)
        left, right = (np.ascontiguousarray(inp[k], dtype=np.float32) for k in ("left", "right"))
        _, _, md = parse_size(a.size)
        res.update(height=int(left.shape[2]), width=int(left.shape[3]), maxdisp=md, threads=a.threads, runs=a.runs)
        run = Runner(a.peer, a.threads, a.onnx, a.weights, md)
        res.update(version=run.version, precision=run.precision)
        t0 = time.perf_counter()
        disp = run.run(left, right)  # warm-up
        res["first_ms"] = (time.perf_counter() - t0) * 1e3
        times = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            disp = run.run(left, right)
            times.append((time.perf_counter() - t0) * 1e3)
        if times:
            res["median_ms"] = statistics.median(times)
            res["times_ms"] = times
        res["peak_rss_mib"] = vm_hwm_mib()
        if a.save_disparity:
            np.save(a.save_disparity, disp.reshape(disp.shape[-2:]))
        if a.fixture:
            fx = np.load(a.fixture_inputs)
            ref = np.load(os.path.join(a.fixture, "disparity_fp64.npy")).astype(np.float64)
            fmd = int(dict(l.strip().split("=", 1) for l in open(os.path.join(a.fixture, "case.txt")) if "=" in l)["maxdisp"])
            frun = run if (a.peer == "torch" and fmd == md) else Runner(a.peer, a.threads, a.fixture_onnx, a.weights, fmd)
            got = frun.run(np.ascontiguousarray(fx["left"], np.float32), np.ascontiguousarray(fx["right"], np.float32))
            err = np.abs(got.reshape(ref.shape).astype(np.float64) - ref)
            res.update(acc_fixture=a.fixture, acc_mean_px=float(err.mean()), acc_max_px=float(err.max()))
    except Exception as e:  # reported as a failed peer, never a traceback in the table
        res["error"] = f"{type(e).__name__}: {str(e).strip().splitlines()[0][:300] if str(e).strip() else ''}"
        print(json.dumps(res), flush=True)
        return 1
    print(json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main() or 0)
