"""dvanet.ros.core, the ROS-free logic of the dvanet-ros node, without ROS installed: message ->
numpy decoding of every encoding, camera_info geometry (binning, ROI, baseline sign), the
DisparityImage conventions, PointCloud2 bytes field by field, stamp pairing, the one-slot queue,
parameters; and the plain package imports and runs without rclpy. Messages are SimpleNamespaces
with the fields of the ROS messages. The ROS end-to-end tests are tests/ros (.ci/run stage 1e)."""
import os
import struct
import subprocess
import sys
import threading
import time
from types import SimpleNamespace as NS

import numpy as np
import pytest

from conftest import DEVICE

from dvanet.ros import core

TOPIC = "/stereo/left/image_rect"


def img(array, encoding, pad=0, big=False):
    a = np.ascontiguousarray(array)
    if a.dtype == np.uint16:
        a = a.astype(">u2" if big else "<u2")
    rows = a.reshape(a.shape[0], -1).view(np.uint8)
    step = rows.shape[1] + pad
    data = np.zeros((a.shape[0], step), np.uint8)
    data[:, :rows.shape[1]] = rows
    data[:, rows.shape[1]:] = 0xAB   # padding bytes must not leak into the image
    return NS(encoding=encoding, height=a.shape[0], width=a.shape[1], step=step, is_bigendian=int(big),
              data=data.tobytes())


def info(w=128, h=64, fx=400.0, fy=400.0, cx=63.5, cy=31.5, tx=0.0, binning=(0, 0), roi=(0, 0, 0, 0), p=None):
    return NS(width=w, height=h, binning_x=binning[0], binning_y=binning[1],
              roi=NS(x_offset=roi[0], y_offset=roi[1], width=roi[2], height=roi[3]),
              p=p if p is not None else [fx, 0.0, cx, tx, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])


# ---- images -----------------------------------------------------------------------------------

@pytest.mark.parametrize("enc,ch", [("mono8", 0), ("rgb8", 3), ("bgr8", 3), ("rgba8", 4), ("bgra8", 4), ("8UC1", 0)])
def test_8bit_encodings_with_padded_rows(enc, ch):
    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, (40, 36) + ((ch,) if ch else ()), dtype=np.uint8)
    d = core.image_from_msg(img(a, enc, pad=5), TOPIC)
    assert d.encoding == enc and d.bgr == enc.startswith("bgr") and (d.width, d.height) == (36, 40)
    assert d.array.dtype == np.uint8 and d.array.flags.c_contiguous and np.array_equal(d.array, a)
    rgb = core.to_rgb8(d)
    want = np.repeat(a[:, :, None], 3, 2) if ch == 0 else a[:, :, :3]
    if enc.startswith("bgr"):
        want = want[:, :, ::-1]
    assert np.array_equal(rgb, want)


@pytest.mark.parametrize("big,enc", [(False, "mono16"), (True, "mono16"), (False, "16UC1")])
def test_mono16_both_byte_orders(big, enc):
    a = np.arange(40 * 33, dtype=np.uint16).reshape(40, 33) * 49
    a[0, :4] = [65535, 257 * 7 + 128, 257 * 7 + 129, 0]
    d = core.image_from_msg(img(a, enc, pad=2, big=big), TOPIC)
    assert d.array.dtype == np.uint16 and np.array_equal(d.array, a)
    rgb = core.to_rgb8(d)
    # round(v / 257), as the library converts 16-bit samples
    assert list(rgb[0, :4, 0]) == [255, 7, 8, 0]
    assert np.array_equal(rgb[..., 1], np.round(a / 257.0).astype(np.uint8))


@pytest.mark.parametrize("change,field", [
    ({"encoding": "yuv422"}, "encoding"), ({"encoding": "32FC1"}, "encoding"), ({"encoding": "8UC3"}, "encoding"),
    ({"step": 3 * 36 - 1}, "step"), ({"data": bytes(10)}, "data"),
    ({"width": 16, "step": 48, "data": bytes(48 * 40)}, "width"), ({"height": 8, "data": bytes(108 * 8)}, "height")])
def test_bad_image_names_topic_and_field(change, field):
    m = img(np.zeros((40, 36, 3), np.uint8), "rgb8")
    for k, v in change.items():
        setattr(m, k, v)
    with pytest.raises(core.MessageError) as e:
        core.image_from_msg(m, TOPIC)
    assert e.value.field == field and e.value.topic == TOPIC
    assert str(e.value).startswith(f"{TOPIC}: {field}: ")
    if field == "encoding":
        assert "mono8, mono16, rgb8, bgr8, rgba8, bgra8" in str(e.value)


def test_model_inputs_mixed_layouts():
    a = np.zeros((32, 32, 3), np.uint8)
    a[..., 0] = 200
    l = core.image_from_msg(img(a, "rgb8"), "l")
    r = core.image_from_msg(img(a[:, :, ::-1], "bgr8"), "r")
    x, y, bgr = core.model_inputs(l, r)
    assert not bgr and np.array_equal(x, y) and x[0, 0, 0] == 200
    x, y, bgr = core.model_inputs(r, r)   # one layout: passed as it is, with the bgr flag
    assert bgr and x is r.array


def test_float_image_round_trip():
    a = np.arange(12, dtype=np.float32).reshape(3, 4) - 0.5
    f = core.image_fields(a)
    assert (f["encoding"], f["step"], f["is_bigendian"], len(f["data"])) == ("32FC1", 16, 0, 48)
    assert struct.unpack_from("<f", f["data"], 4 * 5)[0] == a[1, 1]
    assert np.array_equal(core.float_image_from_fields(NS(**f)), a)


# ---- camera geometry --------------------------------------------------------------------------

def test_camera_info_to_f_and_baseline():
    left = core.camera_from_info(info(cx=60.0), "/l")
    right = core.camera_from_info(info(cx=58.0, tx=-400.0 * 0.12), "/r")
    g = core.stereo_geometry(left, right, "/l", "/r", 128, 64)
    assert (g.f, g.fx, g.fy, g.cx, g.cy) == (400.0, 400.0, 400.0, 60.0, 31.5)
    assert abs(g.t - 0.12) < 1e-15 and g.doffs == 2.0


def test_binning_and_roi_adjust_p():
    # 640x480 calibration, ROI 320x240 at (100, 40), binned 2x2: a 160x120 image
    c = core.camera_from_info(info(w=640, h=480, fx=500.0, fy=510.0, cx=320.0, cy=240.0, tx=-50.0,
                                   binning=(2, 2), roi=(100, 40, 320, 240)), "/r")
    assert c == core.Camera(fx=250.0, fy=255.0, cx=110.0, cy=100.0, tx=-25.0, width=160, height=120)
    # the baseline does not change with binning
    assert -c.tx / c.fx == 0.1


@pytest.mark.parametrize("kw,field", [
    ({"p": [0.0] * 12}, "p[0]"), ({"fy": 0.0}, "p[5]"), ({"p": [400.0, 0, 63.5, 0, 0, 400.0, 31.5, 0, 0, 0, 2.0, 0]}, "p[8:12]"),
    ({"p": [float("nan")] + [0.0] * 11}, "p"), ({"p": [1.0] * 9}, "p"), ({"w": 0}, "width")])
def test_degenerate_camera_info(kw, field):
    with pytest.raises(core.MessageError) as e:
        core.camera_from_info(info(**kw), "/left/camera_info")
    assert (e.value.topic, e.value.field) == ("/left/camera_info", field), str(e.value)


@pytest.mark.parametrize("rkw,size,topic,field", [
    ({"tx": 48.0}, (128, 64), "/r", "p[3]"),              # P[0,3] > 0: a negative baseline (swapped views)
    ({"tx": 0.0}, (128, 64), "/r", "p[3]"),               # the left camera's info on the right topic
    ({"tx": -48.0, "fx": 420.0}, (128, 64), "/r", "p[0]"),  # not one camera matrix
    ({"tx": -48.0, "cy": 33.0}, (128, 64), "/r", "p[6]"),   # rows do not correspond
    ({"tx": -48.0}, (128, 96), "/l", "height"),            # the images are not the calibrated size
])
def test_stereo_geometry_errors(rkw, size, topic, field):
    left = core.camera_from_info(info(), "/l")
    right = core.camera_from_info(info(**rkw), "/r")
    with pytest.raises(core.MessageError) as e:
        core.stereo_geometry(left, right, "/l", "/r", *size)
    assert (e.value.topic, e.value.field) == (topic, field), str(e.value)


# ---- disparity and point cloud ----------------------------------------------------------------

def test_disparity_conventions():
    d = np.array([[10.0, np.inf], [3.0, 0.0]], np.float32)
    lo, hi = core.disparity_range(128, 1.0, 2.0)
    assert (lo, hi) == (-2.0, 125.0)
    r = core.ros_disparity(d, 2.0, lo)
    assert r.dtype == np.float32 and r.tolist() == [[8.0, -3.0], [1.0, -2.0]]   # invalid: min_disparity - 1
    assert core.disparity_range(128, 0.5, 0.0) == (0.0, 126.0)   # 64 candidates at half size
    assert core.disparity_range(192, 0.3, 0.0) == (0.0, 63 / 0.3)


def test_point_cloud_known_depth_and_byte_layout():
    """Constant disparity 8 px, f = 400 px, B = 0.1 m: z = 5 m everywhere; x = (u - cx) z / fx."""
    h, w = 4, 6
    disp = np.full((h, w), 8.0, np.float32)
    disp[1, 2] = -1.0          # invalid marker (min_disparity - 1)
    disp[2, 3] = 0.0           # infinitely far: dropped
    disp[3, 5] = np.nan
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = np.arange(w)[None, :] * 40
    rgb[..., 1] = np.arange(h)[:, None] * 60
    rgb[..., 2] = 7
    geo = core.StereoGeometry(f=400.0, t=0.1, fx=400.0, fy=400.0, cx=2.0, cy=1.0, doffs=0.0)
    pts = core.point_cloud(disp, rgb, geo, 0.0)
    f = core.cloud_fields(pts)
    n = h * w - 3
    assert (f["height"], f["width"], f["point_step"], f["row_step"], f["is_dense"], f["is_bigendian"]) == \
        (1, n, 16, 16 * n, True, False)
    assert f["fields"] == [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("rgb", 12, 7, 1)]
    data = f["data"]
    assert len(data) == 16 * n
    kept = [(v, u) for v in range(h) for u in range(w) if (v, u) not in ((1, 2), (2, 3), (3, 5))]
    for i, (v, u) in enumerate(kept):   # row-major order, every field at its offset, little-endian
        x, y, z = struct.unpack_from("<fff", data, 16 * i)
        (packed,) = struct.unpack_from("<I", data, 16 * i + 12)
        assert z == np.float32(5.0)
        assert x == np.float32((u - 2.0) * 5.0 / 400.0) and y == np.float32((v - 1.0) * 5.0 / 400.0)
        assert packed == (int(rgb[v, u, 0]) << 16) | (int(rgb[v, u, 1]) << 8) | 7
    back = core.cloud_from_fields(NS(fields=[NS(name=a, offset=b, datatype=c, count=d) for a, b, c, d in f["fields"]],
                                     point_step=16, is_bigendian=False, width=n, height=1, data=data))
    assert np.array_equal(back, pts)


def test_model_on_a_synthetic_pair_of_known_disparity_gives_its_depth(dvanet):
    """Random texture, the right view shifted by 8 px: the bundled model's disparity, through the
    node's conversions with f = 100 px and B = 0.1 m, gives z = f B / 8 = 1.25 m."""
    rng = np.random.default_rng(7)
    h, w, shift = 64, 128, 8
    b = rng.integers(0, 256, (h, w + shift)).astype(np.float32)
    b = ((b + np.roll(b, 1, 1) + np.roll(b, 1, 0) + np.roll(b, (1, 1), (0, 1))) / 4).astype(np.uint8)
    left = core.image_from_msg(img(b[:, :w], "mono8"), "/l")
    right = core.image_from_msg(img(b[:, shift:shift + w], "mono8"), "/r")   # x_r = x_l - 8
    lc = core.camera_from_info(info(w=w, h=h, fx=100.0, fy=100.0), "/li")
    rc = core.camera_from_info(info(w=w, h=h, fx=100.0, fy=100.0, tx=-10.0), "/ri")
    geo = core.stereo_geometry(lc, rc, "/li", "/ri", w, h)
    l, r, bgr = core.model_inputs(left, right)
    res = dvanet.Model(device=DEVICE).run(l, r, bgr=bgr)
    lo, _ = core.disparity_range(128, 1.0, geo.doffs)
    d = core.ros_disparity(res.disparity, geo.doffs, lo)
    pts = core.point_cloud(d, core.to_rgb8(left), geo, lo)
    z = pts["z"].reshape(h, w)[:, 2 * shift:]   # every pixel kept; the left strip has no match
    # measured (2026-12-24, PoCL): median disparity 7.59 px, i.e. median z 1.318 m (5.5 % off; the
    # bundled model is blurry and biased low on this texture); bar 2x that: 11 %
    med = float(np.median(z))
    print(f"median z {med:.4f} m (true 1.25)")
    assert abs(med - 1.25) <= 0.11 * 1.25


# ---- pairing ----------------------------------------------------------------------------------

S = 1_000_000_000


def feed(sync, events):
    out, dropped = [], []
    for stream, t in events:
        got, d = sync.add(stream, t, (stream, t))
        dropped += d
        if got:
            out.append(got)
    return out, dropped


def test_exact_pairing_in_any_arrival_order():
    L, R, LI, RI = core.LEFT, core.RIGHT, core.LEFT_INFO, core.RIGHT_INFO
    sets, dropped = feed(core.StereoSync(), [(R, 1 * S), (LI, 1 * S), (L, 1 * S), (L, 2 * S), (RI, 1 * S),
                                             (RI, 2 * S), (LI, 2 * S), (R, 2 * S)])
    assert [t for t, _ in sets] == [1 * S, 2 * S] and dropped == []
    assert sets[0][1] == [(L, S), (R, S), (LI, S), (RI, S)]


def test_newest_complete_set_wins_and_the_older_is_reported_with_what_it_missed():
    L, R, LI, RI = core.LEFT, core.RIGHT, core.LEFT_INFO, core.RIGHT_INFO
    sync = core.StereoSync()
    sets, dropped = feed(sync, [(L, 1 * S), (R, 1 * S), (RI, 1 * S),               # no left info for 1
                                (L, 2 * S), (R, 2 * S), (LI, 2 * S), (RI, 2 * S)])
    assert [t for t, _ in sets] == [2 * S]
    assert core.Unpaired(L, 1 * S, "superseded", (LI,)) in dropped
    # the right image of stamp 1 is covered by its left image's report
    assert core.Unpaired(R, 1 * S, "superseded", ()) in dropped
    _, d = sync.add(L, 1 * S, None)    # older than the last set: stale
    assert d == [core.Unpaired(L, 1 * S, "stale", ())]


def test_approximate_pairing_takes_the_closest_within_slop():
    L, R, LI, RI = core.LEFT, core.RIGHT, core.LEFT_INFO, core.RIGHT_INFO
    ms = 1_000_000
    sync = core.StereoSync(slop_ns=10 * ms)
    sets, _ = feed(sync, [(R, 100 * ms), (R, 108 * ms), (LI, 103 * ms), (RI, 96 * ms), (L, 105 * ms)])
    assert len(sets) == 1 and sets[0][1] == [(L, 105 * ms), (R, 108 * ms), (LI, 103 * ms), (RI, 96 * ms)]
    sets, _ = feed(sync, [(L, 200 * ms), (R, 211 * ms), (LI, 200 * ms), (RI, 200 * ms)])
    assert sets == []   # 11 ms > slop
    assert core.StereoSync(0).slop_ns == 0


def test_queue_overflow():
    L, R = core.LEFT, core.RIGHT
    sync = core.StereoSync(queue_size=2)
    _, dropped = feed(sync, [(L, 1 * S), (L, 2 * S), (L, 3 * S), (R, 9 * S), (R, 8 * S), (R, 7 * S)])
    assert dropped[0] == core.Unpaired(L, 1 * S, "overflow", (R, core.LEFT_INFO, core.RIGHT_INFO))
    assert dropped[1] == core.Unpaired(R, 7 * S, "overflow", (L,))   # the oldest stamp goes, whatever arrived last
    assert sync.pending(L) == 2 and sync.pending(R) == 2
    with pytest.raises(ValueError):
        core.StereoSync(queue_size=0)


# ---- the one-slot queue, statistics, log rate ----------------------------------------------

def test_latest_slot_keeps_the_newest_and_counts_the_dropped():
    s = core.LatestSlot()
    assert s.put(1) is None and s.put(2) == 1 and s.put(3) == 2
    assert s.dropped == 2 and s.take() == 3 and s.take(timeout=0.05) is None
    got = []
    t = threading.Thread(target=lambda: got.append(s.take()))
    t.start()
    time.sleep(0.05)
    s.put(4)
    t.join(5)
    assert got == [4]
    t = threading.Thread(target=lambda: got.append(s.take()))
    t.start()
    s.close()
    t.join(5)
    assert not t.is_alive() and got == [4, None]


def test_stats_and_rate_limiter():
    st = core.Stats()
    st.done(0.25, 200.0)
    st.done(0.75, 400.0)
    st.add("bad")
    s = st.snapshot()
    assert (s["processed"], s["bad"], s["mean_latency_ms"], s["recent_latency_ms"], s["mean_device_ms"]) == \
        (2, 1, 500.0, 500.0, 300.0)
    assert np.isnan(st.snapshot()["recent_latency_ms"]) and st.snapshot()["mean_latency_ms"] == 500.0
    now = [0.0]
    rl = core.RateLimiter(5.0, clock=lambda: now[0])
    assert rl.allow("a") == (True, 0) and rl.allow("a") == (False, 0) and rl.allow("b") == (True, 0)
    now[0] = 4.9
    assert rl.allow("a") == (False, 0)
    now[0] = 5.0
    assert rl.allow("a") == (True, 2)


# ---- parameters -------------------------------------------------------------------------------

def test_device_parameter():
    devs = [NS(index=0, platform="Portable Computing Language", name="pthread-cpu", vendor="AuthenticAMD",
               version="OpenCL 3.0 PoCL 3.1", driver="3.1"),
            NS(index=1, platform="NVIDIA CUDA", name="NVIDIA H100", vendor="NVIDIA", version="OpenCL 3.0 CUDA",
               driver="550")]
    assert core.resolve_device(1, devs) == 1 and core.resolve_device("0", devs) == 0
    assert core.resolve_device("nvidia", devs) == 1 and core.resolve_device("PoCL", devs) == 0
    assert core.resolve_device("h100", devs) == 1
    for bad in (2, "amd gpu", True, 1.5, ""):
        with pytest.raises(ValueError) as e:
            core.resolve_device(bad, devs)
        assert "devices: 0: Portable Computing Language / pthread-cpu; 1: NVIDIA CUDA / NVIDIA H100" in str(e.value)


def test_number_parameters():
    assert core.as_number("scale", 1, float) == 1.0 and isinstance(core.as_number("scale", 1, float), float)
    assert core.as_number("maxdisp", 64.0, int) == 64
    for args in (("maxdisp", 64.5, int), ("scale", "x", float), ("scale", 0.0, float, 0.0, 1.0, True),
                 ("scale", 1.5, float, 0.0, 1.0), ("lr_check", -1.0, float, 0.0), ("slop", float("inf"), float)):
        with pytest.raises(ValueError) as e:
            core.as_number(*args)
        assert str(e.value).startswith(f"parameter {args[0]}: ")


# ---- the package without ROS ------------------------------------------------------------------

def test_plain_package_needs_no_ros():
    code = ("import sys, dvanet, dvanet.ros, dvanet.ros.core\n"
            "assert 'rclpy' not in sys.modules, 'rclpy imported'\n"
            "print(dvanet.ros.main(['dvanet-ros', '--help']))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("dvanet-ros: a ROS 2 stereo node") and r.stdout.strip().endswith("0")
    for name in ("left/image_rect", "right/camera_info", "points2", "min_confidence", "queue_size", "slop"):
        assert name in r.stdout
    r = subprocess.run([sys.executable, "-c", "import dvanet.ros; dvanet.ros.main(['x', '--frobnicate'])"],
                       capture_output=True, text=True)
    assert "unknown argument '--frobnicate'" in r.stderr
    try:
        import rclpy  # noqa: F401
        has_ros = True
    except ImportError:
        has_ros = False
    if not has_ros:   # stage 1c's venv: the console script says what to install
        exe = os.path.join(os.path.dirname(sys.executable), "dvanet-ros")
        assert os.access(exe, os.X_OK), exe
        r = subprocess.run([exe], capture_output=True, text=True)
        assert r.returncode == 2 and "pip install 'dvanet[ros]'" in r.stderr, r.stderr
        r = subprocess.run([sys.executable, "-m", "dvanet.ros", "--help"], capture_output=True, text=True)
        assert r.returncode == 0 and "Publishes" in r.stdout
