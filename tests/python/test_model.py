"""Model.run: parity with the committed end-to-end fixtures within the C++ suite's own bars, the
input conventions (dtype, channels, BGR, strides), and equality with dvanet_cl's outputs."""
import os
import shutil
import tempfile

import numpy as np
import pytest

from conftest import DATA, DEVICE, allclose, build_tool, cpp_bars, run_tool

# tests/test_network.cpp kBars: {"name", mean, max, bias, depth_max, "measured"}
E2E_BARS = cpp_bars("test_network.cpp",
                    r'\{"(\w+)", ([0-9.e+-]+), ([0-9.e+-]+), ([0-9.e+-]+), ([0-9.e+-]+), "[^"]*"\}')
# tests/test_bundled.cpp cases: {"name", mean, max, depth_max}
BUNDLED_BARS = cpp_bars("test_bundled.cpp", r'\{"(\w+_\d+x\d+)", ([0-9.e+-]+), ([0-9.e+-]+), ([0-9.e+-]+)\}')


def case_kv(d):
    with open(os.path.join(d, "case.txt")) as f:
        return dict(line.rstrip("\n").split("=", 1) for line in f if "=" in line)


def test_bars_were_read():
    assert set(E2E_BARS) == {"official", "crop_100x150", "mask_both_96x96", "mask_padb_96x128", "mask_padr_128x96",
                             "md192_64x128", "md192_mask_both_90x84"}
    assert set(BUNDLED_BARS) == {"crop_128x96", "pad_100x80"}


# Three end-to-end cases (maxdisp 64 with padding and the attention mask, maxdisp 192 unpadded and
# padded + masked): the rest are run by the C++ suite through the same library code.
@pytest.mark.parametrize("case", ["mask_both_96x96", "md192_64x128", "md192_mask_both_90x84"])
def test_e2e_parity_within_cpp_bars(dvanet, official_models, case):
    d = os.path.join(DATA, "e2e", case)
    kv = case_kv(d)
    m = official_models(int(kv["maxdisp"]))
    r = m.run(dvanet.read_image(os.path.join(d, "left.png")), dvanet.read_image(os.path.join(d, "right.png")))
    mean_bar, max_bar, bias_bar, depth_bar = E2E_BARS[case]
    d64 = np.load(os.path.join(d, "disparity_fp64.npy")).reshape(r.disparity.shape)
    z64 = np.load(os.path.join(d, "depth_norm_fp64.npy")).reshape(r.depth_norm.shape)
    assert r.disparity.dtype == np.float32 and r.disparity.shape == (int(kv["height"]), int(kv["width"]))
    ok, mx, mean = allclose(r.disparity, d64, max_bar)
    bias = float(np.mean(r.disparity.astype(np.float64) - d64))
    okz, mxz, _ = allclose(r.depth_norm, z64, depth_bar)
    print(f"{case}: mean {mean:.3g} (bar {mean_bar}), max {mx:.3g} (bar {max_bar}), bias {bias:.3g}, depth {mxz:.3g}")
    assert ok and mean <= mean_bar and abs(bias) <= bias_bar and okz


@pytest.mark.parametrize("case", ["crop_128x96", "pad_100x80"])
def test_bundled_model_parity_within_cpp_bars(dvanet, bundled, case):
    d = os.path.join(DATA, "bundled", case)
    r = bundled.run(dvanet.read_image(os.path.join(d, "left.png")), dvanet.read_image(os.path.join(d, "right.png")))
    mean_bar, max_bar, depth_bar = BUNDLED_BARS[case]
    ok, mx, mean = allclose(r.disparity, np.load(os.path.join(d, "disparity_fp64.npy")).reshape(r.disparity.shape),
                            max_bar)
    okz, _, _ = allclose(r.depth_norm, np.load(os.path.join(d, "depth_norm_fp64.npy")).reshape(r.depth_norm.shape),
                         depth_bar)
    assert ok and mean <= mean_bar and okz


def test_result_fields(bundled, small_pair):
    r = bundled.run(*small_pair)
    assert r.disparity.shape == r.depth_norm.shape == (64, 96)
    assert r.disparity.dtype == r.depth_norm.dtype == np.float32
    assert r.disparity.flags.c_contiguous and r.disparity.flags.writeable
    assert set(r.stage_ms) == {"feature extraction", "volume", "aggregation", "regression"}
    assert r.total_ms > 0 and r.started < r.finished
    assert r.channel_attention is None and r.probability is None
    assert r.layer_ms == {}  # per-layer times only with Model(profiling=True) (test_plan.py)
    assert bundled.maxdisp == 128 and bundled.metadata["maxdisp"] == "128"


def test_optional_outputs(bundled, small_pair):
    r = bundled.run(*small_pair, channel_attention=True, probability=True)
    assert r.channel_attention.shape == (32, 64 // 4, 96 // 4)
    assert r.probability.shape == (128, 64, 96)
    # the probabilities sum to 1 over the disparities, and their mean is the disparity
    s = r.probability.astype(np.float64).sum(axis=0)
    # Bars about twice the largest error measured: sum 2.1e-6 / mean 6.7e-5 px on the AMD EPYC with
    # AVX-512 (PoCL, 2026-12-24); 2.4e-7 / 3.1e-5 px on an earlier machine.
    ok, worst, _ = allclose(s, np.ones_like(s), 5e-6)
    assert ok, f"probability sum off by {worst:.3g}"
    mean_d = (r.probability.astype(np.float64) * np.arange(128)[:, None, None]).sum(axis=0)
    ok, worst, _ = allclose(mean_d, r.disparity, 1.5e-4)
    assert ok, f"probability-weighted mean off the disparity by {worst:.3g} px"


def test_input_conventions_give_identical_outputs(bundled, small_pair):
    """Every accepted layout of the same pixels gives bit-identical results (the library is
    deterministic): RGB, BGR with bgr=True, RGBA / BGRA, uint16 = 257 * uint8, strided views."""
    l, r = small_pair
    ref = bundled.run(l, r).disparity
    same = lambda a, b, **kw: np.array_equal(bundled.run(a, b, **kw).disparity, ref)
    assert same(l[..., ::-1], r[..., ::-1], bgr=True)                           # cv2.imread order (a view)
    alpha = np.random.default_rng(1).integers(0, 256, l.shape[:2] + (1,), dtype=np.uint8)
    assert same(np.concatenate([l, alpha], 2), np.concatenate([r, alpha], 2))  # RGBA: alpha ignored
    assert same(np.concatenate([l[..., ::-1], alpha], 2), np.concatenate([r[..., ::-1], alpha], 2), bgr=True)  # BGRA
    assert same(l.astype(np.uint16) * 257, r.astype(np.uint16) * 257)          # round(v / 257)
    assert same(np.asfortranarray(l), np.asfortranarray(r))
    # not the same input: BGR read as RGB changes the result (the flag is not ignored)
    assert not np.array_equal(bundled.run(l[..., ::-1], r[..., ::-1]).disparity, ref)


def _default_cache_dir():
    """Where a Model keeps its programs without cache_dir= (README, "Settings")."""
    v = os.environ.get("DVANET_CL_CACHE_DIR")
    if v is not None:
        return v if v not in ("", "0", "off") else None
    return os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "dvanet-cl")


def test_cache_dir_and_tuning_file(dvanet, bundled, small_pair, tmp_path, monkeypatch, capfd):
    """cache_dir=: the programs are read from and written to that folder; tuning_file=: that file
    is loaded ("off": none). Their environment variables would override them: unset here."""
    l, r = small_pair
    bundled.run(l, r)  # the default cache holds this run's programs
    src = _default_cache_dir()
    monkeypatch.delenv("DVANET_CL_CACHE_DIR", raising=False)
    monkeypatch.delenv("DVANET_TUNING", raising=False)
    # A cache folder holding the default cache's programs but the upsample2d ones (hard links where
    # possible: no copy): a Model on it compiles that program and stores it there, under the same
    # key (source and options) as in the default cache, and finds the others there (a few seconds,
    # not a cold build of every program).
    cache = tmp_path / "cache"
    cache.mkdir()
    have = set(os.listdir(src)) if src and os.path.isdir(src) else set()
    for n in have:
        if n.endswith(".bin") and not n.startswith("upsample2d-"):
            try:
                os.link(os.path.join(src, n), cache / n)
            except OSError:
                shutil.copy2(os.path.join(src, n), cache / n)
    ref = bundled.run(l, r).disparity
    out = dvanet.Model(device=DEVICE, cache_dir=str(cache)).run(l, r).disparity
    assert np.array_equal(out, ref)
    new = {n for n in os.listdir(cache) if n.startswith("upsample2d-")}
    assert new, "no upsample2d program was stored in cache_dir"
    if have:
        assert new <= have, f"{new} not among the default cache's upsample2d programs"
    # tuning_file=: a damaged file there is read (a warning naming it, the defaults used); "off":
    # not read
    bad = tmp_path / "tune-bad.txt"
    bad.write_bytes(b"dvanet-cl tuning 1\nconv3d_tile 16 \xff\xfe\n")
    capfd.readouterr()
    assert np.array_equal(dvanet.Model(device=DEVICE, cache_dir=str(cache), tuning_file=str(bad)).run(l, r).disparity, ref)
    err = capfd.readouterr().err
    assert "warning: ignoring the tuning file (defaults used)" in err and str(bad) in err, err
    dvanet.Model(device=DEVICE, cache_dir=str(cache), tuning_file="off")
    assert "tuning file" not in capfd.readouterr().err


def test_gray_layouts(bundled, small_pair):
    gl, gr = small_pair[0][..., 1], small_pair[1][..., 1]
    ref = bundled.run(gl, gr).disparity
    assert np.array_equal(bundled.run(gl[..., None], gr[..., None]).disparity, ref)
    assert np.array_equal(bundled.run(np.repeat(gl[..., None], 3, 2), np.repeat(gr[..., None], 3, 2)).disparity, ref)
    # uint16 rounding, round(v / 257): 257 k + 128 -> k (from above), and 257 k - 128 -> k (from below,
    # where a truncating conversion would give k - 1)
    assert np.array_equal(bundled.run(gl.astype(np.uint16) * 257 + 128, gr.astype(np.uint16) * 257 + 128).disparity, ref)
    below = lambda g: np.where(g > 0, g.astype(np.int32) * 257 - 128, 0).astype(np.uint16)
    assert (gl > 0).mean() > 0.5  # most pixels take the from-below path
    assert np.array_equal(bundled.run(below(gl), below(gr)).disparity, ref)


def test_equals_dvanet_cl(dvanet, bundled, small_pair):
    """The same pair through dvanet_cl: its PFM and 16-bit PNG are byte-identical to write_pfm /
    write_png16 of Model.run's result."""
    exe = build_tool("dvanet_cl")
    with tempfile.TemporaryDirectory() as t:
        # the pair as two binary PPM (P6) files, which numpy alone can write
        lp, rp = os.path.join(t, "p.ppm"), os.path.join(t, "right.ppm")
        for path, im in ((lp, small_pair[0]), (rp, small_pair[1])):
            with open(path, "wb") as f:
                f.write(b"P6\n%d %d\n255\n" % (im.shape[1], im.shape[0]) + im.tobytes())
        run_tool([exe, "-q", "--no-color", "-d", str(DEVICE), "-o", os.path.join(t, "cli"), lp, rp])
        r = bundled.run(dvanet.read_image(lp), dvanet.read_image(rp))
        assert np.array_equal(dvanet.read_image(lp), small_pair[0])
        dvanet.write_pfm(os.path.join(t, "py_disp.pfm"), r.disparity)
        dvanet.write_png16(os.path.join(t, "py_disp.png"), r.disparity)
        dvanet.write_pfm(os.path.join(t, "py_depthnorm.pfm"), r.depth_norm)
        for a, b in (("cli/p_disp.pfm", "py_disp.pfm"), ("cli/p_disp.png", "py_disp.png"),
                     ("cli/p_depthnorm.pfm", "py_depthnorm.pfm")):
            with open(os.path.join(t, a), "rb") as fa, open(os.path.join(t, b), "rb") as fb:
                assert fa.read() == fb.read(), f"{a} differs from {b}"


def test_confidence_validity_and_scale(dvanet, bundled, small_pair):
    # Confidence: the probability mass of the integer disparities within +-2 px of the disparity,
    # checked against the probability volume of the same run (float64 sum; measured 1.4e-7 on the AMD
    # EPYC with AVX-512, 2e-7 on an earlier machine: bar 4e-7).
    r = bundled.run(*small_pair, confidence=True, probability=True)
    assert r.confidence.shape == (64, 96) and r.confidence.dtype == np.float32
    d = np.arange(128, dtype=np.float64)[:, None, None]
    near = np.abs(d - r.disparity.astype(np.float64)[None]) <= 2.0
    want = (r.probability.astype(np.float64) * near).sum(axis=0)
    ok, worst, _ = allclose(r.confidence, want, 4e-7)
    assert ok, f"confidence off the probability mass by {worst:.3g}"
    assert r.valid is None and np.isfinite(r.disparity).all()
    # min_confidence: invalid exactly where the confidence is below the threshold, +inf there.
    c = float(np.median(r.confidence))
    v = bundled.run(*small_pair, min_confidence=c)
    low = v.confidence < c
    assert 0 < low.sum() < low.size
    assert np.array_equal(v.valid == 0, low)
    assert np.isinf(v.disparity[low]).all() and np.isfinite(v.disparity[~low]).all()
    # lr_check: the right view's disparity comes back; some pixels fail the check (left border).
    lr = bundled.run(*small_pair, lr_check=1.0)
    assert lr.disparity_right.shape == (64, 96)
    assert 0 < (lr.valid == 0).sum() < lr.valid.size
    # ... exactly where the rule (README "Confidence, left-right check and scale"; src/model/stereo_post.cpp) says: valid iff
    # d = disparity(x) is finite, xr = round(x - d) (halves away from zero) lies in the image and
    # |d - disparity_right(xr)| <= 1; the left disparity is the plain run's, +inf where invalid.
    dl = r.disparity.astype(np.float64)
    xs = np.arange(96, dtype=np.float64)[None, :] - dl
    xr = np.floor(xs + 0.5)
    inside = np.isfinite(dl) & (xr >= 0) & (xr < 96)
    xri = np.where(inside, xr, 0).astype(np.int64)
    dr = np.take_along_axis(lr.disparity_right.astype(np.float64), xri, axis=1)
    want_valid = inside & (np.abs(dl - dr) <= 1.0)
    assert np.array_equal(lr.valid != 0, want_valid), f"{int((lr.valid != 0).sum())} valid vs {int(want_valid.sum())} by the rule"
    assert np.array_equal(lr.disparity[want_valid], r.disparity[want_valid]) and np.isinf(lr.disparity[~want_valid]).all()
    # scale: the output keeps the input's size and the model its full-size maxdisp.
    half = dvanet.Model(device=DEVICE, scale=0.5)
    assert half.scale == 0.5 and half.maxdisp == 128
    h = half.run(*small_pair)
    assert h.disparity.shape == (64, 96) and np.isfinite(h.disparity).all()
    with pytest.raises(dvanet.InputError):
        dvanet.Model(device=DEVICE, scale=1.5)


def test_self_test(dvanet):
    # The packaged fixture through every kernel path of this device; the default path must pass.
    r = dvanet.self_test(DEVICE)
    assert r["default_pass"] is True
    assert r["width"] == 128 and r["height"] == 96 and r["fixture"].endswith("dvanet_synth.selftest.bin")
    names = [p["name"] for p in r["paths"]]
    assert r["paths"][0]["is_default"] and len(names) == 7 and "conv3d direct" in names and "fp16 storage" in names
    # Every path runs on the test device (the fixture is 128x96: no device limit applies) and passes
    # its bars; a path that did not run fails here instead of being left out.
    for p in r["paths"]:
        assert p["ran"], f"self-test path {p['name']!r} did not run: {p['note']}"
        assert p["pass"] and p["mean_abs"] <= p["mean_bar"] and p["max_abs"] <= p["max_bar"], p
    with pytest.raises(dvanet.InputError):  # a fixture made for other weights
        dvanet.self_test(DEVICE, weights=os.path.join(DATA, "e2e", "official", "weights.ckpt"),
                         fixture=r["fixture"])


def test_precision_fp16(dvanet, bundled):
    """Model(precision="fp16"): half storage of the volumes (README "Precision") on the bundled
    crop_128x96 against float64 within the C++ bars of tests/test_precision_e2e.cpp (measured mean
    2.47e-4 PoCL, 2.55e-4 Intel, max 1.40e-3 px), less device memory than fp32, and a bad value
    refused by name."""
    d = os.path.join(DATA, "bundled", "crop_128x96")
    m = dvanet.Model(device=DEVICE, precision="fp16")
    left, right = dvanet.read_image(os.path.join(d, "left.png")), dvanet.read_image(os.path.join(d, "right.png"))
    r = m.run(left, right)
    d64 = np.load(os.path.join(d, "disparity_fp64.npy")).reshape(r.disparity.shape)
    ok, mx, mean = allclose(r.disparity, d64, 2.8e-3)
    print(f"fp16 crop_128x96: mean {mean:.3g} (bar 5.1e-4), max {mx:.3g} (bar 2.8e-3)")
    assert ok and mean <= 5.1e-4
    assert not np.array_equal(r.disparity, bundled.run(left, right).disparity)  # the fp16 path did run
    # Memory at 384x1248 with maxdisp 192 (the README's figure; the C++ test holds the 55 % bar): the
    # official weights' model planned in fp16 needs less than in fp32 (measured 460.5 vs 841.3 MiB).
    # (At the bundled model's maxdisp 128 the float32 2D feature scratch sets the peak and fp16 saves
    # nothing: 599.3 vs 592.4 MiB, README "Precision".)
    w = os.path.join(DATA, "e2e", "official", "weights.ckpt")
    m32 = dvanet.Model(device=DEVICE, weights=w, maxdisp=192)
    m16 = dvanet.Model(device=DEVICE, weights=w, maxdisp=192, precision="fp16")
    assert m16.memory_needed(1248, 384) < 0.6 * m32.memory_needed(1248, 384)
    with pytest.raises(dvanet.InputError, match="precision='fp8'"):
        dvanet.Model(device=DEVICE, precision="fp8")
