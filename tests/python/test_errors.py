"""Every error class on its cases: the hierarchy, the C++ messages, and hostile weights files built
here (the C++ tests' generators in Python: a pickle that reduces os.system, truncations, wrong keys)
that are refused without executing anything."""
import io
import os
import pickle
import struct
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from conftest import DEVICE, OFFICIAL_CKPT


def test_hierarchy(dvanet):
    assert issubclass(dvanet.InputError, dvanet.Error) and issubclass(dvanet.InputError, ValueError)
    assert issubclass(dvanet.WeightsError, dvanet.InputError)
    assert issubclass(dvanet.DeviceError, dvanet.Error) and issubclass(dvanet.DeviceError, RuntimeError)
    for c in (dvanet.ClError, dvanet.BuildError, dvanet.DeviceLimitError):
        assert issubclass(c, dvanet.DeviceError)
    assert issubclass(dvanet.DeviceIndexError, dvanet.InputError) and issubclass(dvanet.DeviceIndexError, dvanet.DeviceError)
    assert issubclass(dvanet.OutputError, OSError) and issubclass(dvanet.BusyError, RuntimeError)


@pytest.mark.parametrize("make, match", [
    (lambda l: l.astype(np.float32), "left image: unsupported dtype float32"),
    (lambda l: l.astype(np.int16), "left image: unsupported dtype int16"),
    (lambda l: l[..., :2], "left image: 2 channels"),
    (lambda l: l[None], "left image: 4-D array"),
    (lambda l: l[:31], "left image is 96x31: images must be at least 32x32"),
    (lambda l: l[:, :48], "left image is 48x64, right image 96x64"),
])
def test_input_errors(dvanet, bundled, small_pair, make, match):
    l, r = small_pair
    with pytest.raises(dvanet.InputError) as e:
        bundled.run(make(l), make(r) if "right" not in match else r)
    assert match.split(",")[0] in str(e.value)
    assert isinstance(e.value, ValueError)


def test_bad_maxdisp(dvanet):
    with pytest.raises(dvanet.InputError, match="invalid maxdisp 100: it must be a positive multiple of 64"):
        dvanet.Model(device=DEVICE, maxdisp=100)


def write_zip_ckpt(path, payload):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
        z.writestr("archive/data.pkl", payload)
        z.writestr("archive/version", "3\n")


class Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_hostile_pickle_is_refused_without_executing(dvanet, tmp_path):
    marker = tmp_path / "executed"
    p = tmp_path / "evil.ckpt"
    write_zip_ckpt(p, pickle.dumps({"conv.weight": Evil(marker)}, protocol=2))
    with pytest.raises(dvanet.WeightsError, match=r"refusing pickle global '(os|posix)\.system'"):
        dvanet.Model(str(p), device=DEVICE)
    assert not marker.exists()


def safetensors_bytes(tensors, metadata=None):
    header, blob = {}, b""
    for name, a in tensors.items():
        raw = a.astype("<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [len(blob), len(blob) + len(raw)]}
        blob += raw
    if metadata:
        header["__metadata__"] = metadata
    import json
    h = json.dumps(header).encode()
    return struct.pack("<Q", len(h)) + h + blob


def test_weights_errors(dvanet, tmp_path):
    bundled_bytes = open(dvanet.bundled_model(), "rb").read()
    cases = {
        "truncated.safetensors": (bundled_bytes[:len(bundled_bytes) // 2], "truncated.safetensors"),
        "huge_header.safetensors": (struct.pack("<Q", 1 << 60) + b"{}", "huge_header.safetensors"),
        "wrong_keys.safetensors": (safetensors_bytes({"not.a.layer": np.zeros((2, 2))}), "not.a.layer"),
        "nan.safetensors": (safetensors_bytes({"w": np.array([1.0, np.nan])}), "'w'"),
        "empty.ckpt": (b"", "empty.ckpt"),
        "truncated.ckpt": (open(OFFICIAL_CKPT, "rb").read()[:100000], "truncated.ckpt"),
    }
    for name, (data, needle) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(dvanet.WeightsError) as e:
            dvanet.Model(str(p), device=DEVICE)
        assert needle in str(e.value), (name, str(e.value))
    with pytest.raises(dvanet.InputError, match="missing.safetensors"):
        dvanet.Model(str(tmp_path / "missing.safetensors"), device=DEVICE)


def test_device_index_out_of_range(dvanet):
    with pytest.raises(dvanet.DeviceError) as e:
        dvanet.Model(device=99)
    assert isinstance(e.value, dvanet.InputError)
    assert "device index 99 is out of range; valid devices:" in str(e.value)


def test_device_limit_error(dvanet, small_pair, monkeypatch):
    # a 96x64 pair needs 55 MB with the bundled model (memory_needed), 512x256 285 MB
    monkeypatch.setenv("DVANET_DEVICE_MEM_LIMIT", "100M")
    m = dvanet.Model(device=DEVICE)
    assert m.memory_needed(512, 256) > 100 << 20 > m.memory_needed(96, 64)
    m.run(*small_pair)  # fits
    big = np.zeros((256, 512), np.uint8)
    with pytest.raises(dvanet.DeviceLimitError, match="a 512x256 pair at maxdisp 128"):
        m.run(big, big)


def test_cl_error_names_the_call(dvanet, small_pair, monkeypatch):
    monkeypatch.setenv("DVANET_FAULT_INJECT", "40:CL_OUT_OF_RESOURCES")
    with pytest.raises(dvanet.ClError) as e:
        dvanet.Model(device=DEVICE).run(*small_pair)
    assert e.value.status_name == "CL_OUT_OF_RESOURCES" and e.value.status == -5
    assert e.value.call.startswith("cl") and e.value.call in str(e.value)
    assert "failed with CL_OUT_OF_RESOURCES (-5)" in str(e.value)


def test_no_platform_is_a_device_error(tmp_path):
    """With no OpenCL platform (an empty ICD folder), list_devices raises DeviceError."""
    env = dict(os.environ, OCL_ICD_VENDORS=str(tmp_path), OPENCL_VENDOR_PATH=str(tmp_path))
    code = ("import dvanet\ntry:\n    dvanet.list_devices()\nexcept dvanet.DeviceError as e:\n"
            "    print('DeviceError:', e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("DeviceError:") and "pocl-opencl-icd" in r.stdout, r.stdout


def test_output_error(dvanet, tmp_path):
    with pytest.raises(dvanet.OutputError) as e:
        dvanet.write_pfm(tmp_path / "no" / "such" / "dir.pfm", np.zeros((2, 2), np.float32))
    assert "dir.pfm" in str(e.value)


def test_array_errors_of_io_functions(dvanet, tmp_path):
    with pytest.raises(dvanet.InputError, match="2-D HxW array expected"):
        dvanet.write_pfm(tmp_path / "x.pfm", np.zeros((2, 2, 2), np.float32))
    with pytest.raises(dvanet.InputError, match="missing.pfm"):
        dvanet.read_pfm(tmp_path / "missing.pfm")
    (tmp_path / "bad.pfm").write_bytes(b"Pf\n3 2\n-1\n" + b"\0" * 8)
    with pytest.raises(dvanet.InputError, match="bad.pfm"):
        dvanet.read_pfm(tmp_path / "bad.pfm")
    with pytest.raises(dvanet.InputError, match="valid"):
        dvanet.metrics(np.zeros((4, 4)), np.zeros((4, 4)), valid=np.ones((3, 4), bool))
