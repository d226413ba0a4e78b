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
3. full generator (all textures, slants): same comparison, mean |diff| <= 2.0 levels and
   median <= 0.75 levels on non-occluded interior pixels (high-frequency textures are resampled
   twice, so single pixels may differ more); the geometry is exact: the right-view disparity
   map, interpolated at x_r = x - d, equals d to 1e-4 px on the same pixels.
4. occlusion mask: every pixel marked occluded either leaves the right frame or is covered in
   the right view by a surface with a larger disparity; depth target == 1/max(d, 1).
5. determinism: the held-out set is identical for the same seed.
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import synth  # noqa: E402
from synth import Layer, SceneGenerator, Everything, Ellipse, Polygon, Blob  # noqa: E402

H, W, MAXD = 96, 192, 64
GEN = SceneGenerator(MAXD)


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
    assert st[:, 0].mean() <= 2.0, st[:, 0].mean()
    assert np.median(st[:, 1]) <= 0.75, np.median(st[:, 1])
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


if __name__ == "__main__":
    test_integer_disparity_exact()
    print("integer disparities: exact (max err <= 1e-3)")
    w = test_slanted_smooth_textures()
    print(f"slanted planes, smooth textures: max err {w:.3f} levels (tol 0.5)")
    st = test_random_scenes()
    print(f"random scenes: mean err {st[:, 0].mean():.3f} (tol 2.0), median of medians "
          f"{np.median(st[:, 1]):.3f} (tol 0.75); geometry exact to 1e-4 px")
    test_occlusion_semantics()
    print("occlusion mask semantics: OK")
    test_fixed_set_deterministic()
    print("fixed set deterministic: OK")
    print("ALL PASSED")
