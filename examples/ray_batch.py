#!/usr/bin/env python3
"""Stereo pairs through DVANet at scale with Ray Data: one dvanet.Model per worker.

    pip install . "ray[data]"
    python examples/ray_batch.py --left-dir left/ --right-dir right/ -o out/            # local Ray
    python examples/ray_batch.py --address ray://head:10001 --left-dir /shared/left \\
        --right-dir /shared/right -o /shared/out --workers 8      # a cluster: one GPU per worker if it has GPUs

Pairs are matched by file name (as `dvanet_cl --left-dir L --right-dir R`), or listed in a text
file (--list FILE: one "LEFT RIGHT" per line). Each pair gives the files dvanet_cl writes with
--no-color, byte for byte the same: STEM_disp.pfm, STEM_disp.png (16-bit, round(256 d)) and
STEM_depthnorm.pfm, where STEM is the left file's stem.

Workers: a Ray Data actor pool of --workers callable-class instances, each holding one dvanet.Model
(loaded once, in __init__). When the cluster has GPUs (or with --gpus-per-worker 1) every actor
gets one GPU from Ray and opens the OpenCL GPU device that matches it (with CUDA_VISIBLE_DEVICES
set by Ray an NVIDIA platform shows only that GPU; otherwise the k-th GPU device for Ray GPU id k);
else actors take --cpus-per-worker CPUs and open --device (PoCL's CPU device by default). On a
cluster the input paths and the output folder must be visible to every node (a shared file
system). Exit status: 0 when every pair was written, 1 when some failed (listed), 2 on bad
arguments.
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Dict, List, Tuple

import numpy as np

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".pnm", ".tif", ".tiff", ".webp")


def find_pairs(args: argparse.Namespace) -> List[Tuple[str, str]]:
    if args.list:
        pairs = []
        with open(args.list) as f:
            for n, line in enumerate(f, 1):
                parts = line.split()
                if not parts:
                    continue
                if len(parts) != 2:
                    raise ValueError(f"{args.list}:{n}: expected 'LEFT RIGHT', got {line.strip()!r}")
                pairs.append((parts[0], parts[1]))
        return pairs
    if not (args.left_dir and args.right_dir):
        raise ValueError("give --left-dir and --right-dir, or --list FILE")
    names = sorted(n for n in os.listdir(args.left_dir) if n.lower().endswith(IMAGE_EXTS))
    missing = [n for n in names if not os.path.isfile(os.path.join(args.right_dir, n))]
    if missing:
        raise ValueError(f"{args.right_dir}: no right view for {', '.join(missing[:5])}")
    return [(os.path.join(args.left_dir, n), os.path.join(args.right_dir, n)) for n in names]


def opencl_gpu_device(ray_gpu_ids: List[int]) -> int:
    """The flat OpenCL index of the GPU Ray gave this actor: the k-th GPU device, k = its first id."""
    import dvanet
    gpus = [d.index for d in dvanet.list_devices() if d.type == "GPU"]
    if not gpus:
        raise RuntimeError("this worker was given a GPU by Ray but sees no OpenCL GPU device")
    # Ray sets CUDA_VISIBLE_DEVICES to the actor's GPU, so an NVIDIA OpenCL platform shows only that
    # one; other vendors show every GPU and the Ray id picks it.
    k = 0 if len(gpus) == 1 else int(ray_gpu_ids[0]) % len(gpus)
    return gpus[k]


class Stereo:
    """The callable class of the actor pool: one dvanet.Model per actor, one row per pair."""

    def __init__(self, weights: str, maxdisp: int, device: int, use_gpu: bool, out_dir: str):
        import dvanet
        import ray
        if use_gpu:
            device = opencl_gpu_device(ray.get_gpu_ids())
        self.model = dvanet.Model(weights or None, device=device, maxdisp=maxdisp or None)
        self.out_dir = out_dir

    def __call__(self, row: Dict[str, str]) -> Dict[str, str]:
        import dvanet
        left, right = row["left"], row["right"]
        try:
            r = self.model.run(dvanet.read_image(left), dvanet.read_image(right))
            stem = os.path.splitext(os.path.basename(left))[0]
            base = os.path.join(self.out_dir, stem)
            dvanet.write_pfm(base + "_disp.pfm", r.disparity)
            dvanet.write_png16(base + "_disp.png", r.disparity)
            dvanet.write_pfm(base + "_depthnorm.pfm", r.depth_norm)
            return {"left": left, "error": "", "ms": str(round(r.total_ms, 1))}
        except dvanet.Error as e:  # one bad pair does not stop the others
            return {"left": left, "error": f"{type(e).__name__}: {e}", "ms": ""}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--left-dir")
    p.add_argument("--right-dir")
    p.add_argument("--list", help="text file of 'LEFT RIGHT' lines instead of two folders")
    p.add_argument("-o", "--out", required=True, help="output folder (created)")
    p.add_argument("-w", "--weights", default="", help="weights file (default: the bundled model)")
    p.add_argument("--maxdisp", type=int, default=0, help="multiple of 64 (default: the model's own)")
    p.add_argument("-d", "--device", type=int, default=0, help="OpenCL device of CPU workers (default 0)")
    p.add_argument("--workers", type=int, default=2, help="actors, i.e. Models (default 2)")
    p.add_argument("--cpus-per-worker", type=float, default=1, help="CPUs Ray reserves per actor (default 1)")
    p.add_argument("--gpus-per-worker", type=float, default=None,
                   help="1: one GPU per actor, the OpenCL GPU device chosen to match; 0: CPU workers on "
                        "--device (default: 1 when the Ray cluster has GPUs, else 0)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: all)")
    args = p.parse_args(argv)

    try:
        pairs = find_pairs(args)
    except (ValueError, OSError) as e:
        print(f"ray_batch.py: {e}", file=sys.stderr)
        return 2
    if not pairs:
        print("no pairs found", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    out_dir = os.path.abspath(args.out)

    import ray
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False)
    ctx = ray.data.DataContext.get_current()
    ctx.enable_progress_bars = False

    # one pair per block, so that the actors share the work pair by pair
    ds = ray.data.from_items([{"left": os.path.abspath(l), "right": os.path.abspath(r)} for l, r in pairs],
                             override_num_blocks=len(pairs))
    if args.gpus_per_worker is None:
        args.gpus_per_worker = 1 if ray.cluster_resources().get("GPU", 0) > 0 else 0
    use_gpu = args.gpus_per_worker > 0
    res = ds.map(Stereo,
                 fn_constructor_kwargs=dict(weights=args.weights, maxdisp=args.maxdisp, device=args.device,
                                            use_gpu=use_gpu, out_dir=out_dir),
                 compute=ray.data.ActorPoolStrategy(size=args.workers),
                 num_cpus=args.cpus_per_worker,
                 num_gpus=args.gpus_per_worker if use_gpu else None).take_all()
    failed = [r for r in res if r["error"]]
    for r in sorted(res, key=lambda r: r["left"]):
        print(f"{r['left']}: {r['error'] or r['ms'] + ' ms'}")
    print(f"{len(res) - len(failed)} of {len(pairs)} pairs written to {out_dir}")
    ray.shutdown()
    return 1 if failed or len(res) != len(pairs) else 0


if __name__ == "__main__":
    sys.exit(main())
