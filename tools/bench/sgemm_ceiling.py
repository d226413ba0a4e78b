#!/usr/bin/env python3
"""FP32 ceiling of this CPU: numpy (OpenBLAS) SGEMM on large square matrices, median of N runs after
a warm-up, at the given thread count. Prints one JSON line."""
import argparse
import json
import statistics
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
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
    info = {}
    try:
        from threadpoolctl import threadpool_info

        info = [{k: d.get(k) for k in ("internal_api", "version", "num_threads", "architecture")} for d in threadpool_info()]
    except Exception:  # threadpoolctl is optional
        pass
    print(json.dumps({"n": a.n, "median_ms": med * 1e3, "gflops": 2 * a.n ** 3 / med * 1e-9, "numpy": np.__version__,
                      "blas": info}))


if __name__ == "__main__":
    main()
