#!/usr/bin/env python3
"""FP32 ceiling of this CPU: numpy (OpenBLAS) SGEMM on large square matrices, median of N runs after a
warm-up, at the given thread count. Prints one JSON line.

  python sgemm_ceiling.py [--n 4096] [--runs 5] [--threads 2]

OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE (set on some machines for older OpenBLAS builds) force an old
kernel and slow a current numpy: when either is set, the script runs itself again without both (in
that one command only) before numpy loads OpenBLAS, with OPENBLAS_NUM_THREADS = --threads. The JSON
says which kernel then ran (threadpoolctl's "architecture", when threadpoolctl is installed) and
which of the two variables were removed.
"""
import argparse
import json
import os
import statistics
import sys
import time

FORCING = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    want = str(a.threads)
    if any(k in os.environ for k in FORCING) or os.environ.get("OPENBLAS_NUM_THREADS") != want:
        env = {k: v for k, v in os.environ.items() if k not in FORCING}
        removed = [k for k in FORCING if k in os.environ]
        env["OPENBLAS_NUM_THREADS"] = want
        env["SGEMM_CEILING_REMOVED"] = ",".join(removed) or "-"
        os.execve(sys.executable, [sys.executable] + sys.argv, env)
    import numpy as np

    rng = np.random.default_rng(0)
    x = rng.standard_normal((a.n, a.n), dtype=np.float32)
    y = rng.standard_normal((a.n, a.n), dtype=np.float32)
    x @ y
    t = []
    for _ in range(a.runs):
        t0 = time.perf_counter()
        x @ y
        t.append(time.perf_counter() - t0)
    med = statistics.median(t)
    info = []
    try:
        from threadpoolctl import threadpool_info

        info = [{k: d.get(k) for k in ("internal_api", "version", "num_threads", "architecture")} for d in threadpool_info()]
    except Exception:  # threadpoolctl is optional
        pass
    removed = os.environ.get("SGEMM_CEILING_REMOVED", "-")
    print(json.dumps({"n": a.n, "threads": a.threads, "median_ms": med * 1e3, "gflops": 2 * a.n ** 3 / med * 1e-9,
                      "numpy": np.__version__, "blas": info, "removed_env": [] if removed == "-" else removed.split(","),
                      "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
                      "OPENBLAS_L2_SIZE": os.environ.get("OPENBLAS_L2_SIZE")}))


if __name__ == "__main__":
    main()
