#!/usr/bin/python3
"""Tests of the synthetic stereo generator (plain asserts).

Run:  /usr/bin/python3 tools/synth/test_synth.py        (or with pytest, if installed)

What is checked (photometric effects OFF, float colours before 8-bit quantization):
1. integer fronto-parallel disparities, any texture: warping the right view by the left
   disparity reproduces the left view EXACTLY on non-occluded pixels (max |diff| <= 1e-3 levels).
2. slanted planes with band-limited textures: warping (linear interpolation of the right view at
   x - d) reproduces the left view on non-occluded pixels whose two interpolation taps lie on the
   same surface, max |diff| <= 0.5 grey levels (the residual is the interpolation error of a
   smooth signal, not a geometric error).
3. full generator (all textures, slants; photographs made by this test, so that no installed
   package changes the scenes): same comparison, over 20 scenes the median of the per-scene mean
   |diff| <= 1.6 levels and the median of the per-scene medians <= 1.0 level on non-occluded
   interior pixels (high-frequency textures are resampled twice, so single pixels and single
   scenes may differ more); the geometry is exact: the right-view disparity
   map, interpolated at x_r = x - d, equals d to 1e-4 px on the same pixels.
4. occlusion mask: every pixel marked occluded either leaves the right frame or is covered in
   the right view by a surface with a larger disparity; depth target == 1/max(d, 1).
5. determinism: the held-out set is identical for the same seed.
6. photographs: load_photos reads every listed file of a folder, and a missing folder or file is
   an error naming it (never a silent change of the generated data); photos=[] is procedural only.
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import synth  # noqa: E402
from synth import Layer, SceneGenerator, Everything, Ellipse, Polygon, Blob  # noqa: E402

H, W, MAXD = 96, 192, 64


def synthetic_photos(seed=11, n=4):
    """Photograph-like images made here (smooth shading, sharp-edged regions, fine grain), so that
    the generator's photo-texture path is exercised with the same pixels on every machine, whatever
    is installed (the training itself reads Debian's python3-skimage photographs: load_photos)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        h, w = int(rng.integers(150, 260)), int(rng.integers(200, 340))
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        img = np.empty((h, w, 3), np.float32)
        img[:] = rng.uniform(40, 200, 3)
        img += (rng.uniform(-0.3, 0.3) * xx + rng.uniform(-0.3, 0.3) * yy)[..., None]
        for _ in range(int(rng.integers(4, 12))):
            cx, cy, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(8, 60)
            m = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
            img[m] = rng.uniform(0, 255, 3)
        img += rng.normal(0, rng.uniform(1, 12), (h, w, 1)).astype(np.float32)
        out.append(np.clip(img, 0, 255).astype(np.float32))
    return out


GEN = SceneGenerator(MAXD, photos=synthetic_photos())


def warp_right_to_left(right, disp):
    """Sample the right image at (x - d, y) with linear interpolation along rows."""
    h, w = disp.shape
    yy, xx = np.mgrid[0:h, 0:w]
    xr = xx - disp.astype(np.float64)
    x0 = np.floor(xr).astype(np.int64)
    f = (xr - x0)[..., None]
    x0c = np.clip(x0, 0, w - 1)
    x1c = np.clip(x0 + 1, 0, w - 1)
    return right[yy, x0c] * (1 - f) + right[yy, x1c] * f, x0, x0 + 1


def interior_noc(s, x0, x1):
    """Non-occluded pixels whose two interpolation taps in the right view show the same layer."""
    w = s["disp"].shape[1]
    yy = np.mgrid[0:s["disp"].shape[0], 0:w][0]
    ok = s["noc"] & (x0 >= 0) & (x1 <= w - 1)
    lr = s["layer_right"]
    k = s["layer_left"]
    ok &= lr[yy, np.clip(x0, 0, w - 1)] == k
    ok &= lr[yy, np.clip(x1, 0, w - 1)] == k
    return ok


def _shapes(rng):
    return [Ellipse(60, 40, 25, 15, 0.3), Polygon([120, 170, 150, 110], [10, 20, 70, 60]),
            Blob(40, 75, 14, np.array([0.2, 0.1]), np.array([0.0, 1.0])),
            Polygon([150, 200, 205, 140], [50, 55, 90, 95])]


def test_integer_disparity_exact():
    rng = np.random.default_rng(1)
    for trial in range(6):
        Wt = W + MAXD + 4
        layers = [Layer(Everything(), float(rng.integers(1, 20)), 0, 0,
                        GEN.bank.sample(rng, H, Wt))]
        for shp in _shapes(rng):
            layers.append(Layer(shp, float(rng.integers(20, MAXD - 1)), 0, 0,
                                GEN.bank.sample(rng, H, Wt)))
        s = GEN.sample(rng, H, W, photometric=False, layers=layers)
        warped, x0, x1 = warp_right_to_left(s["right_f"], s["disp"])
        m = s["noc"]
        assert m.mean() > 0.5
        err = np.abs(warped - s["left_f"])[m]
        assert err.max() <= 1e-3, (trial, err.max())


def test_slanted_smooth_textures():
    rng = np.random.default_rng(2)
    worst = 0.0
    for trial in range(6):
        Wt = W + MAXD + 4

        def smooth_tex():
            return synth.TextureBank.noise(rng, H, Wt, scales=[16, 32, 48], beta=1.0)
        layers = [Layer(Everything(), 5.0 + 3 * trial, 0.08, 0.05, smooth_tex())]
        for i, shp in enumerate(_shapes(rng)):
            b, c = rng.uniform(-0.3, 0.3, 2)
            cx, cy = 100, 50
            a = rng.uniform(30, 50) - b * cx - c * cy
            layers.append(Layer(shp, a, b, c, smooth_tex()))
        s = GEN.sample(rng, H, W, photometric=False, layers=layers)
        warped, x0, x1 = warp_right_to_left(s["right_f"], s["disp"])
        m = interior_noc(s, x0, x1)
        assert m.mean() > 0.4
        err = np.abs(warped - s["left_f"])[m]
        worst = max(worst, err.max())
        assert err.max() <= 0.5, (trial, err.max())
    return worst


def test_random_scenes():
    rng = np.random.default_rng(3)
    stats = []
    for trial in range(20):
        s = GEN.sample(rng, H, W, photometric=False)
        d = s["disp"]
        assert np.isfinite(d).all() and d.min() >= GEN.lo - 1e-4 and d.max() <= GEN.hi + 1e-4
        warped, x0, x1 = warp_right_to_left(s["right_f"], d)
        m = interior_noc(s, x0, x1)
        err = np.abs(warped - s["left_f"])[m]
        stats.append((err.mean(), np.median(err)))
        # geometry: right-view disparity at x_r = x - d equals d
        dr = s["disp_right"].astype(np.float64)
        xr = np.mgrid[0:H, 0:W][1] - d.astype(np.float64)
        f = xr - x0
        yy = np.mgrid[0:H, 0:W][0]
        dri = dr[yy, np.clip(x0, 0, W - 1)] * (1 - f) + dr[yy, np.clip(x1, 0, W - 1)] * f
        gerr = np.abs(dri - d)[m]
        assert gerr.size == 0 or gerr.max() <= 1e-4, (trial, gerr.max())
        assert np.all(s["depth"] == (1.0 / np.maximum(d, 1.0)).astype(np.float32))
    st = np.array(stats)
    # Per-trial means are heavy-tailed (0.2 to 14 levels: one high-frequency texture resampled
    # twice dominates a trial), so both bounds are on medians over the 20 trials. Measured over
    # seeds 0-29 of this test (synthetic photos): median of per-trial means 0.48-1.38 (this seed
    # 0.59), median of per-trial medians 0.20-0.86 (this seed 0.20). The bounds sit above every
    # seed's value and below what a geometric error gives: warping by d + 0.5 px here yields
    # 2.19 / 1.45, by d + 0.25 px 1.22 / 0.82 (the median of medians bound catches neither alone
    # at 0.25; the exact-geometry check above does).
    assert np.median(st[:, 0]) <= 1.6, np.median(st[:, 0])
    assert np.median(st[:, 1]) <= 1.0, np.median(st[:, 1])
    return st


def test_occlusion_semantics():
    rng = np.random.default_rng(4)
    for trial in range(10):
        layers = GEN.random_layers(rng, H, W)
        s = GEN.sample(rng, H, W, photometric=False, layers=layers)
        d = s["disp"].astype(np.float64)
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
        xr = xx - d
        covered = np.zeros((H, W), bool)
        for k, L in enumerate(layers):
            dk = L.disp_right(xr, yy)
            covered |= (s["layer_left"] != k) & (dk > d + 1e-6) & L.shape.contains(xr + dk, yy)
        expect_occ = (xr < 0) | covered
        assert np.array_equal(~s["noc"], expect_occ)
        # and a non-occluded pixel's surface really is the front one in the right view: where the
        # nearest right pixel is unambiguous (|x_r - round(x_r)| < 0.25 and same layer on both
        # sides), the right view's layer there is the left pixel's layer
        xi = np.rint(xr).astype(np.int64)
        sure = s["noc"] & (np.abs(xr - xi) < 0.25) & (xi >= 1) & (xi <= W - 2)
        yi = yy.astype(np.int64)
        lr = s["layer_right"]
        same_nb = (lr[yi, np.clip(xi - 1, 0, W - 1)] == lr[yi, np.clip(xi + 1, 0, W - 1)])
        sure &= same_nb
        agree = lr[yi, np.clip(xi, 0, W - 1)] == s["layer_left"]
        assert agree[sure].mean() > 0.99, agree[sure].mean()


def test_fixed_set_deterministic():
    a = synth.make_fixed_set(3, 64, 128, MAXD, seed=7, gen=GEN)
    b = synth.make_fixed_set(3, 64, 128, MAXD, seed=7, gen=GEN)
    for x, y in zip(a, b):
        assert np.array_equal(x["left"], y["left"]) and np.array_equal(x["disp"], y["disp"])
        assert x["left"].dtype == np.uint8 and x["left"].shape == (64, 128, 3)


def test_photo_loading():
    import tempfile
    from PIL import Image
    names = [n for n in synth.PHOTO_FILES if not any(e in n for e in synth.EXCLUDED)]
    with tempfile.TemporaryDirectory() as tmp:
        missing_dir = os.path.join(tmp, "nowhere")
        for bad, want in ((missing_dir, "nowhere"),):
            try:
                synth.load_photos(bad)
            except FileNotFoundError as e:
                assert want in str(e) and "python3-skimage" in str(e), str(e)
            else:
                raise AssertionError("load_photos accepted a missing folder")
        rng = np.random.default_rng(5)
        for i, n in enumerate(names):
            a = rng.integers(0, 256, (8 + i, 12, 3), dtype=np.uint8)
            im = Image.fromarray(a) if i % 3 else Image.fromarray(a[..., 0])   # grey ones too
            im.save(os.path.join(tmp, n), quality=95) if n.endswith(".jpg") else \
                im.save(os.path.join(tmp, n))
        photos = synth.load_photos(tmp)
        assert len(photos) == len(names)
        assert all(p.dtype == np.float32 and p.ndim == 3 and p.shape[2] == 3 for p in photos)
        assert [p.shape[0] for p in photos] == [8 + i for i in range(len(names))]
        os.environ["DVANET_SYNTH_PHOTOS"] = tmp
        try:
            bank = synth.TextureBank()
            assert len(bank.photos) == len(names) and tmp in bank.source, bank.source
        finally:
            del os.environ["DVANET_SYNTH_PHOTOS"]
        os.remove(os.path.join(tmp, names[-1]))
        try:
            synth.load_photos(tmp)
        except FileNotFoundError as e:
            assert names[-1] in str(e) and "1 of" in str(e), str(e)
        else:
            raise AssertionError("load_photos accepted a folder with a photograph missing")
    assert synth.TextureBank([]).photos == [] and "procedural" in synth.TextureBank([]).source


if __name__ == "__main__":
    test_integer_disparity_exact()
    print("integer disparities: exact (max err <= 1e-3)")
    w = test_slanted_smooth_textures()
    print(f"slanted planes, smooth textures: max err {w:.3f} levels (tol 0.5)")
    st = test_random_scenes()
    print(f"random scenes: median of mean errors {np.median(st[:, 0]):.3f} (tol 1.6), median of "
          f"medians {np.median(st[:, 1]):.3f} (tol 1.0); geometry exact to 1e-4 px")
    test_occlusion_semantics()
    print("occlusion mask semantics: OK")
    test_fixed_set_deterministic()
    print("fixed set deterministic: OK")
    test_photo_loading()
    print("photographs: loaded from a folder, missing folder / file rejected by name: OK")
    print("ALL PASSED")
