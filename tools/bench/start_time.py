#!/usr/bin/env python3
"""Cold and warm start of dvanet_cl (bench/run_bench.sh): seconds from launch to the end of a 64x64 pair
at maxdisp 64, first with empty program caches (ours and PoCL's), then twice with both filled.

  python start_time.py BUILD_DIR WEIGHTS OUT_DIR     -> {"cold": s, "warm": s, "warm2": s}
"""
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2

build, weights, out = sys.argv[1:4]
pair = cv2.imread("examples/motorcycle_pair.png")
h, w = pair.shape[:2]
small = cv2.hconcat([pair[:64, :64], pair[:64, w // 2:w // 2 + 64]])
cv2.imwrite(os.path.join(out, "small.png"), small)
cache, pocl_cache = tempfile.mkdtemp(), tempfile.mkdtemp()
res = {}
for name in ("cold", "warm", "warm2"):
    env = dict(os.environ, DVANET_CL_CACHE_DIR=cache, POCL_CACHE_DIR=pocl_cache)
    t0 = time.perf_counter()
    subprocess.run([os.path.join(build, "dvanet_cl"), "-q", "--maxdisp", "64", "-w", weights, "-o", out,
                    os.path.join(out, "small.png")], check=True, env=env)
    res[name] = time.perf_counter() - t0
print(json.dumps(res))
