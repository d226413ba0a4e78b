"""read_pfm / write_pfm / write_png16 / read_image, metrics() and wrde() on cases built here with
known answers, and wrde() against dvanet_eval --json on the same files."""
import json
import os
import struct

import numpy as np
import pytest

from conftest import DATA, allclose, build_tool, run_tool


def test_pfm_round_trip_and_layout(dvanet, tmp_path):
    a = np.arange(6, dtype=np.float32).reshape(2, 3) * 0.5 - 1
    p = tmp_path / "a.pfm"
    dvanet.write_pfm(p, a)
    raw = p.read_bytes()
    # Middlebury layout: "Pf", "W H", scale -1 (little-endian), rows bottom to top
    assert raw == b"Pf\n3 2\n-1.0\n" + a[::-1].astype("<f4").tobytes()
    b = dvanet.read_pfm(p)
    assert b.dtype == np.float32 and np.array_equal(a, b)
    dvanet.write_pfm(p, a.astype(np.float64))  # real dtypes are converted to float32
    assert np.array_equal(dvanet.read_pfm(p), a)


def test_read_pfm_big_endian_colour(dvanet, tmp_path):
    v = np.arange(12, dtype=np.float32).reshape(2, 2, 3)
    p = tmp_path / "c.pfm"
    p.write_bytes(b"PF\n2 2\n1.0\n" + v[::-1].astype(">f4").tobytes())
    out = dvanet.read_pfm(p)
    assert out.shape == (2, 2, 3) and np.array_equal(out, v)


def png16_values(path):
    """Decodes a 16-bit gray PNG (filters 0-4) with zlib only."""
    import zlib
    raw = open(path, "rb").read()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, w = 8, b"", 0
    while pos < len(raw):
        n, kind = struct.unpack(">I4s", raw[pos:pos + 8])
        body = raw[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, ctype = struct.unpack(">IIBB", body[:10])
            assert depth == 16 and ctype == 0
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    data, bpp, stride = zlib.decompress(idat), 2, w * 2
    rows, prev = [], bytearray(stride)
    for y in range(h):
        f, line = data[y * (stride + 1)], bytearray(data[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b, c = prev[i], prev[i - bpp] if i >= bpp else 0
            if f == 1: line[i] = (line[i] + a) & 255
            elif f == 2: line[i] = (line[i] + b) & 255
            elif f == 3: line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(np.frombuffer(bytes(line), ">u2"))
        prev = line
    return np.array(rows)


def test_png16_kitti_convention(dvanet, tmp_path):
    d = np.array([[0.0, 0.5, 1.0 / 256], [1.0, 255.99, 1000.0], [np.nan, np.inf, -3.0]], np.float32)
    p = tmp_path / "d.png"
    dvanet.write_png16(p, d)
    # round(256 d) clamped to [1, 65535]; 0 where not finite
    assert np.array_equal(png16_values(p), [[1, 128, 1], [256, 65533, 65535], [0, 0, 1]])


def test_read_image_converts_like_the_cli(dvanet, tmp_path):
    g = np.array([[0, 10, 255], [7, 128, 3]], np.uint8)
    p = tmp_path / "g.pgm"
    p.write_bytes(b"P5\n3 2\n255\n" + g.tobytes())
    im = dvanet.read_image(p)
    assert im.shape == (2, 3, 3) and im.dtype == np.uint8
    assert np.array_equal(im, np.repeat(g[..., None], 3, 2))


def known_metric_case():
    gt = np.full((10, 12), 10.0, np.float32)
    est = gt.copy()
    err = np.zeros(100)
    err[:40], err[40:70], err[70:90], err[90:] = 0.5, -1.5, 2.5, 5.0
    est.flat[:100] += err
    # pixels 100..119: excluded as ground truth (0, NaN, >= max_disp) or by the mask
    gt.flat[100:105], gt.flat[105:110], gt.flat[110:115] = 0.0, np.nan, 300.0
    valid = np.ones(gt.shape, bool)
    valid.flat[115:120] = False
    est.flat[100:120] = 99.0
    return est, gt, valid


def test_metrics_known_answer(dvanet):
    est, gt, valid = known_metric_case()
    m = dvanet.metrics(est, gt, valid)
    assert m["valid_pixels"] == 100
    # EPE = (40*0.5 + 30*1.5 + 20*2.5 + 10*5) / 100
    assert abs(m["epe"] - 1.65) <= 1e-6  # float32 sums of exact halves: exact
    assert (m["bad1"], m["bad2"], m["bad3"], m["bad4"], m["d1"]) == (0.6, 0.3, 0.1, 0.1, 0.1)
    # without the mask the 5 masked pixels (error 89) count too
    m2 = dvanet.metrics(est, gt)
    assert m2["valid_pixels"] == 105 and abs(m2["epe"] - (165 + 5 * 89) / 105) <= 1e-9 * 105
    assert np.isnan(dvanet.metrics(est, np.zeros_like(gt))["epe"])


def test_wrde_known_answer(dvanet):
    """Every estimate 1/1.1 of the truth: every depth 1.1x too far, relative error 10 % in every bin,
    so WRDE and the three segment means are 10 %."""
    h, w = 60, 80
    gt = np.tile(np.linspace(20, 60, w, dtype=np.float32), (h, 1))
    est = (gt / np.float32(1.1)).astype(np.float32)
    f, b = 700.0, 0.5          # z = 350 / d: 5.8 .. 17.5 m
    r = dvanet.wrde(est, gt, f, b, zmin=5, zmax=18, res=1, min_images=1)
    for k in ("wrde", "wrde_near", "wrde_medium", "wrde_far"):
        assert abs(r[k] - 10.0) <= 1e-3, (k, r[k])  # measured 2e-5 (float32 disparities)
    assert r["wrde_kept_bins"] == len(r["curve"]) > 3 and r["pairs"] == 1
    # two copies of the image: the same figures, two images per bin
    r2 = dvanet.wrde([est, est], [gt, gt], f, b, zmin=5, zmax=18, res=1, min_images=2)
    assert abs(r2["wrde"] - r["wrde"]) <= 1e-12 and r2["pairs"] == 2
    # the paper's rule (10 images per bin) keeps nothing for one pair, and says so
    r3 = dvanet.wrde(est, gt, f, b, zmin=5, zmax=18, res=1)
    assert r3["wrde"] is None and any("--min-images" in n for n in r3["notes"])


def test_wrde_equals_dvanet_eval_json(dvanet, tmp_path):
    exe = build_tool("dvanet_eval")
    rng = np.random.default_rng(5)
    gt = rng.uniform(5, 90, (48, 64)).astype(np.float32)
    gt[:4, :6] = 0
    est = (gt + rng.normal(0, 2, gt.shape)).astype(np.float32)
    dvanet.write_pfm(tmp_path / "est.pfm", est)
    dvanet.write_pfm(tmp_path / "gt.pfm", gt)
    run_tool([exe, "--est", str(tmp_path / "est.pfm"), "--gt", str(tmp_path / "gt.pfm"), "--focal", "700",
              "--baseline", "0.5", "--doffs", "1.5", "--zmin", "3", "--zmax", "60", "--res", "2", "--min-images",
              "1", "--json", str(tmp_path / "e.json"), "--quiet"])
    cli = json.loads((tmp_path / "e.json").read_text())
    py = dvanet.wrde(est, gt, 700, 0.5, 1.5, zmin=3, zmax=60, res=2, min_images=1)
    for d in [cli, py] + cli["methods"] + py["methods"]:
        for k in ("evaluated", "method", "ms_per_pair"):
            d.pop(k, None)
    cli["wrde_config"].pop("camera")
    py["wrde_config"].pop("camera")
    assert py == cli
    assert cli["wrde"] is not None and cli["epe"] > 1


def test_wrde_refuses_bad_config(dvanet):
    z = np.ones((40, 40), np.float32)
    with pytest.raises(dvanet.InputError, match="res"):
        dvanet.wrde(z, z, 700, 0.5, zmin=5, zmax=18, res=0)
    with pytest.raises(dvanet.InputError, match=r"est\[0\] is 40x40, gt\[0\] 40x20"):
        dvanet.wrde(z, z[:20], 700, 0.5, zmin=5, zmax=18, res=1)
