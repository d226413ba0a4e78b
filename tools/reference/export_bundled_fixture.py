#!/usr/bin/env python3
"""Expected output of the BUNDLED model (models/dvanet_synth.safetensors) on a crop of the bundled
example, computed by the reference in float64 from the same file: tests/data/bundled/.

usage: PY tools/reference/export_bundled_fixture.py [--model models/dvanet_synth.safetensors]
       [--maxdisp N]        (PY: a Python with torch, numpy and PIL, e.g. /usr/bin/python3 with
                            Debian's python3-torch, or a venv with PyPI torch)

Rerun whenever the bundled model changes (tests/test_bundled.cpp checks that the file's CRC-32 and
size equal the ones recorded here, and then the outputs). The crop is 96x128 pixels of each half of
examples/motorcycle_pair.png at (x0, y0) = (64, 16): padded to 96x128, no padding; a second,
80x100 crop at (20, 30) exercises the top/right padding with the bundled weights. The weights are
read from the safetensors file (F16/F32/I64) and cast exactly to float64; maxdisp defaults to the
file's metadata "maxdisp" when present, else 64.

It also writes the device self-test's fixture next to the model (models/dvanet_synth.selftest.bin,
read by `dvanet_cl --self-test` and dvanet::self_test(), installed with the model): the first crop's
two views and its float64 disparity, in this little-endian layout (src/model/self_test.cpp parses it):
  8 bytes  magic "DVSELFT1"
  u32 x 6  version (1), width, height, maxdisp, model file size, model file CRC-32
  u8       left view, height x width x 3 (RGB, rows top to bottom)
  u8       right view, the same
  f64      disparity, height x width
  u32      CRC-32 of every byte before it
"""
import argparse
import hashlib
import json
import os
import struct
import sys
import zlib

import numpy as np
import torch
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import dvanet_ref as ref  # noqa: E402
from export_fixtures import save_npy, case_geometry, write_case_txt  # noqa: E402

CROPS = [("crop_128x96", 64, 16, 128, 96), ("pad_100x80", 20, 30, 100, 80)]  # name, x0, y0, w, h


def read_safetensors(path):
    data = open(path, "rb").read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n].decode("utf-8"))
    meta = header.pop("__metadata__", {}) or {}
    sd = {}
    for k, h in header.items():
        b, e = h["data_offsets"]
        dt = {"F16": "<f2", "F32": "<f4", "I64": "<i8"}[h["dtype"]]
        a = np.frombuffer(data, dtype=dt, count=(e - b) // np.dtype(dt).itemsize, offset=8 + n + b)
        a = a.reshape(h["shape"])
        sd[k] = torch.from_numpy(a.astype(np.int64 if h["dtype"] == "I64" else np.float64))
    return sd, meta, hashlib.sha256(data).hexdigest(), zlib.crc32(data)


SELFTEST_MAGIC = b"DVSELFT1"


def write_selftest(path, left, right, d64, maxdisp, model_bytes, model_crc):
    h, w = d64.shape
    assert left.shape == (h, w, 3) and right.shape == (h, w, 3)
    body = SELFTEST_MAGIC + struct.pack("<6I", 1, w, h, maxdisp, model_bytes, model_crc)
    body += left.astype(np.uint8).tobytes() + right.astype(np.uint8).tobytes()
    body += np.ascontiguousarray(d64, dtype="<f8").tobytes()
    body += struct.pack("<I", zlib.crc32(body))
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(body)
    os.replace(tmp, path)
    print(f"{path}: self-test fixture {w}x{h}, maxdisp {maxdisp}, {len(body)} bytes")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=os.path.join(REPO, "models", "dvanet_synth.safetensors"))
    ap.add_argument("--maxdisp", type=int, default=0)
    ap.add_argument("--out", default=os.path.join(REPO, "tests", "data", "bundled"))
    ap.add_argument("--selftest", default="",
                    help="the self-test fixture to write (default: MODEL with .safetensors -> .selftest.bin)")
    args = ap.parse_args()
    sd, meta, sha, crc = read_safetensors(args.model)
    maxdisp = args.maxdisp or int(meta.get("maxdisp", 64))
    model = ref.DVANet(maxdisp)
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in sd.items()},
                          strict=True)
    model.eval()
    pair = Image.open(os.path.join(REPO, "examples", "motorcycle_pair.png")).convert("RGB")
    W2, H = pair.size
    halves = [pair.crop((0, 0, W2 // 2, H)), pair.crop((W2 // 2, 0, W2, H))]
    os.makedirs(args.out, exist_ok=True)
    for name, x0, y0, w, h in CROPS:
        d = os.path.join(args.out, name)
        os.makedirs(d, exist_ok=True)
        box = (x0, y0, x0 + w, y0 + h)
        halves[0].crop(box).save(os.path.join(d, "left.png"))
        halves[1].crop(box).save(os.path.join(d, "right.png"))
        L = np.array(Image.open(os.path.join(d, "left.png")).convert("RGB"))
        R = np.array(Image.open(os.path.join(d, "right.png")).convert("RGB"))
        d32, z32 = ref.run_padded(model.float(), L, R)
        # float64 from the same (exactly cast) values: the F16 weights are exact in float64
        model64 = ref.DVANet(maxdisp)
        model64.load_state_dict(sd, strict=True)
        model64.double().eval()
        d64, z64 = ref.run_padded(model64, L, R)
        save_npy(os.path.join(d, "disparity_fp64.npy"), d64)
        if name == CROPS[0][0]:
            st = args.selftest or os.path.splitext(args.model)[0] + ".selftest.bin"
            write_selftest(st, L, R, d64, maxdisp, os.path.getsize(args.model), crc)
        save_npy(os.path.join(d, "depth_norm_fp64.npy"), z64)
        ed = np.abs(d32.astype(np.float64) - d64)
        write_case_txt(os.path.join(d, "case.txt"), case_geometry(h, w, maxdisp),
                       [("crop_x0", x0), ("crop_y0", y0),
                        ("source", "examples/motorcycle_pair.png, both halves cropped at [x0,x0+width) x [y0,y0+height)"),
                        ("model", "models/dvanet_synth.safetensors"), ("model_sha256", sha),
                        ("model_crc32", f"{crc:08x}"), ("model_bytes", os.path.getsize(args.model)),
                        ("f32_vs_f64_disparity_mean", f"{ed.mean():.3e}"),
                        ("f32_vs_f64_disparity_max", f"{ed.max():.3e}"),
                        ("disparity_range", f"{d64.min():.3f} {d64.max():.3f}")])
        print(f"bundled/{name}: maxdisp {maxdisp}, {h}x{w}, disparity [{d64.min():.2f}, {d64.max():.2f}], "
              f"reference f32 vs f64 mean {ed.mean():.3e} max {ed.max():.3e}; model sha256 {sha[:16]}")


if __name__ == "__main__":
    main()
