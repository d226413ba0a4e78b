"""Shared fixtures of the Python suite (tests/python). The suite tests the INSTALLED package
(`pip install .`): it never imports from the source tree (test_package.py checks that).

Environment: DVANET_BUILD_DIR (default <repo>/build): where the CMake build's dvanet_cl and
dvanet_eval are, for the comparisons with the command-line tools; DVANET_TEST_DEVICE (default 0):
the OpenCL device, an index or part of a platform name as for the C++ suite."""
import os
import re
import subprocess

import numpy as np
import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DATA = os.path.join(REPO, "tests", "data")
OFFICIAL_CKPT = os.path.join(DATA, "e2e", "official", "weights.ckpt")


def _test_device():
    """DVANET_TEST_DEVICE as the C++ suite reads it (docs/testing.md): a flat device index, or a
    case-insensitive part of a platform name, which must match (no silent fallback)."""
    v = os.environ.get("DVANET_TEST_DEVICE", "0").strip() or "0"
    if v.isdigit():
        return int(v)
    import dvanet
    for d in dvanet.list_devices():
        if v.lower() in d.platform.lower():
            return d.index
    raise RuntimeError(f"DVANET_TEST_DEVICE={v}: no OpenCL platform matches; devices: {dvanet.list_devices()}")


DEVICE = _test_device()


def build_tool(name):
    """Path of a CMake-built tool; fails (never skips) when it is missing."""
    p = os.path.join(os.environ.get("DVANET_BUILD_DIR", os.path.join(REPO, "build")), name)
    assert os.access(p, os.X_OK), f"{p} not found: build it (cmake --build build --target {name}) or set DVANET_BUILD_DIR"
    return p


def run_tool(args, **kw):
    r = subprocess.run(args, capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{args} failed ({r.returncode}): {r.stderr}"
    return r


def allclose(a, b, atol, rtol=0.0):
    """|a - b| <= atol + rtol |b| everywhere (NaN fails); returns (ok, max |a - b|, mean |a - b|)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    assert a.shape == b.shape, f"{a.shape} vs {b.shape}"
    d = np.abs(a - b)
    ok = bool(np.all(d <= atol + rtol * np.abs(b)))  # NaN compares False
    return ok, float(np.max(d)), float(np.mean(d))


def cpp_bars(test_file, pattern):
    """The parity bars of a C++ test, read from its source so that both suites use the same limits."""
    with open(os.path.join(REPO, "tests", test_file)) as f:
        text = f.read()
    return {m.group(1): tuple(float(x) for x in m.groups()[1:]) for m in re.finditer(pattern, text)}


@pytest.fixture(scope="session")
def dvanet():
    import dvanet as d
    return d


@pytest.fixture(scope="session")
def bundled(dvanet):
    return dvanet.Model(device=DEVICE)


@pytest.fixture(scope="session")
def official_models(dvanet):
    cache = {}

    def get(maxdisp):
        if maxdisp not in cache:
            cache[maxdisp] = dvanet.Model(OFFICIAL_CKPT, device=DEVICE, maxdisp=maxdisp)
        return cache[maxdisp]
    return get


@pytest.fixture(scope="session")
def small_pair(dvanet):
    """64x96 crop of the bundled example pair (left, right: uint8 HxWx3 RGB)."""
    l = dvanet.read_image(os.path.join(DATA, "bundled", "crop_128x96", "left.png"))
    r = dvanet.read_image(os.path.join(DATA, "bundled", "crop_128x96", "right.png"))
    return np.ascontiguousarray(l[16:80, 16:112]), np.ascontiguousarray(r[16:80, 16:112])
