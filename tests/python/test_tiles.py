"""max_memory / tile_plan (README "Tiles") through the Python package: the budget reaches the
library's planner, a tiled run agrees with the untiled one within the bars of tests/test_tiles.cpp's
1x2 case (the same pair and model), the library's peak stays within the budget, and bad budgets are
the typed errors naming the argument."""
import os

import numpy as np
import pytest

from conftest import DEVICE, REPO, cpp_bars


def motorcycle_crop(dvanet, x, y, w, h):
    d = os.path.join(REPO, "tests", "data", "middlebury", "Motorcycle")
    cut = lambda im: np.ascontiguousarray(im[y:y + h, x:x + w])
    return cut(dvanet.read_image(os.path.join(d, "im0.png"))), cut(dvanet.read_image(os.path.join(d, "im1.png")))


def test_max_memory_runs_tiles_within_the_budget(dvanet):
    l, r = motorcycle_crop(dvanet, 300, 60, 160, 384)  # test_tiles.cpp's 1x2 pair
    whole = dvanet.Model(device=DEVICE, maxdisp=64)
    need = whole.memory_needed(160, 384)
    p0 = whole.tile_plan(160, 384)
    assert not p0["tiled"] and p0["budget"] == 0 and p0["untiled_bytes"] == need
    budget = need - 1  # one byte short of the whole pair: the planner must cut it
    m = dvanet.Model(device=DEVICE, maxdisp=64, max_memory=budget)
    p = m.tile_plan(160, 384)
    assert p["tiled"] and (p["tiles_x"], p["tiles_y"]) == (1, 2), p
    assert p["budget"] == budget and p["tile_bytes"] <= budget and p["untiled_bytes"] == need
    assert dvanet.Model(device=DEVICE, maxdisp=64, max_memory=str(budget)).tile_plan(160, 384) == p  # bytes as a string
    u = whole.run(l, r).disparity
    t = m.run(l, r).disparity
    assert m.peak_device_bytes <= budget
    # The C++ test's bars for this case: {tx, ty, mean, max, share > 1 px, ...}
    bars = cpp_bars("test_tiles.cpp", r'(?s)(1x2) tiles \(a tall pair\).*?\{1, 2, ([0-9.e-]+), ([0-9.e-]+), ([0-9.e-]+)')
    assert "1x2" in bars, "the bars of test_tiles.cpp's 1x2 case were not found"
    mean_bar, max_bar, over1_bar = bars["1x2"]
    d = np.abs(t.astype(np.float64) - u.astype(np.float64))
    assert np.isfinite(d).all()
    assert d.mean() <= mean_bar and d.max() <= max_bar and (d > 1).mean() <= over1_bar, (d.mean(), d.max(), (d > 1).mean())
    assert d.max() > 0  # tiled for real: the squeeze-excitation means differ per tile


def test_bad_budgets_are_typed_errors(dvanet):
    for bad in ("12X", "-5M", "", 0, -1, 1.5, True):
        with pytest.raises(dvanet.InputError, match="max_memory"):
            dvanet.Model(device=DEVICE, maxdisp=64, max_memory=bad)
    tiny = dvanet.Model(device=DEVICE, maxdisp=64, max_memory="1M")
    with pytest.raises(dvanet.DeviceLimitError, match="memory budget of 1 MiB"):
        tiny.tile_plan(160, 384)
