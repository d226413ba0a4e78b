"""dvanet.plan / list_device_profiles (README "Plan") through the Python package: the planned layers
are those a profiled run times, the plan of a device profile needs no OpenCL device and names the
GPU kernels, the program dump is written, and a bad profile is an InputError naming it."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import DEVICE


def test_plan_layers_are_the_timed_layers(dvanet):
    rng = np.random.default_rng(3)
    l = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    r = np.roll(l, -5, axis=1)
    m = dvanet.Model(device=DEVICE, maxdisp=64, profiling=True)
    layer_ms = m.run(l, r).layer_ms
    timed = set(layer_ms)
    assert all(v >= 0 for v in layer_ms.values()) and sum(layer_ms.values()) > 0
    p = dvanet.plan(96, 64, device=DEVICE, maxdisp=64)
    # the device memory of the run (peak_device_bytes) is the plan's, weights and scratch included
    assert m.peak_device_bytes == p["device_bytes"]
    assert (p["width"], p["height"], p["maxdisp"], p["profile"]) == (96, 64, 64, "")
    d = dvanet.list_devices()[DEVICE]
    assert p["device_class"] == ("gpu" if d.type != "CPU" else "intel-cpu" if "Intel" in d.platform else "cpu")
    assert {x["layer"] for x in p["launches"]} == timed
    assert set(p["layer_cost"]) <= timed and p["device_bytes"] > 0
    for x in p["launches"]:
        assert x["program"] and x["kernel"] and len(x["global"]) in (0, 1, 2, 3), x
        if x["local"]:
            assert len(x["local"]) == len(x["global"]) and all(g % s == 0 for g, s in zip(x["global"], x["local"])), x


def test_plan_of_a_gpu_profile_without_opencl(dvanet, tmp_path):
    names = [n for n, _ in dvanet.list_device_profiles()]
    assert "nvidia-h100" in names and "amd-mi250" in names and "intel-arc-a770" in names
    # In a child process that sees no OpenCL platform at all (ocl-icd finds no vendor file).
    empty = tmp_path / "no_vendors"
    empty.mkdir()
    dump = tmp_path / "programs"
    code = ("import dvanet, json; p = dvanet.plan(1248, 384, maxdisp=192, profile='nvidia-h100', "
            f"dump_programs={str(dump)!r}); print(json.dumps(p))")
    env = dict(os.environ, OCL_ICD_VENDORS=str(empty))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    p = json.loads(out.stdout)
    assert p["profile"] == "nvidia-h100" and p["maxdisp"] == 192 and p["device_class"] == "gpu"
    assert len({x["layer"] for x in p["launches"]}) == 97
    assert any(x["kernel"] == "conv3d_wino_chunked" for x in p["launches"])
    assert not any(x["kernel"] == "conv3d_wino" for x in p["launches"])  # 48 KB: the whole block does not fit
    assert (dump / "plan.json").is_file() and any(f.suffix == ".cl" for f in dump.iterdir())


def test_plan_refuses_an_unknown_profile(dvanet):
    with pytest.raises(dvanet.InputError, match="nvidia-h1000.*known: "):
        dvanet.plan(96, 64, profile="nvidia-h1000")
