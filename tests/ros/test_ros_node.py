"""dvanet-ros end to end over ROS 2 (Fast DDS on this machine): a plain rclpy publisher (this
process) sends the bundled 128x96 pair and its camera_infos; the node's DisparityImage equals
dvanet_cl's PFM of the same pair and dvanet.Model's result, its PointCloud2 has z = f B / d and the
left view's colours, the confidence equals the model's; a burst gives the newest pair and a drop
count; each bad message is one error naming the topic and field, and the next good pair is answered;
examples/ros_play_folder.py's pairs come back; SIGINT ends the node cleanly. Every wait has a timeout that fails the test."""
import os
import signal
import time

import numpy as np

from conftest import BASELINE, FRAME, FX, DEVICE, pyconf, camera_info, image_msg

from dvanet.ros import core


def _reference(pair, tmp_path):
    """dvanet_cl's PFMs of the pair (the CLI, stage 1's build) and dvanet.Model's outputs."""
    import dvanet
    left, right, lp, rp = pair
    cli = pyconf.build_tool("dvanet_cl")
    pyconf.run_tool([cli, "-d", str(DEVICE), "-q", "--no-color", "--confidence", "-o", str(tmp_path), lp, rp])
    pfm = dvanet.read_pfm(tmp_path / "left_disp.pfm")
    conf_pfm = dvanet.read_pfm(tmp_path / "left_conf.pfm")
    m = dvanet.Model(device=DEVICE).run(left, right, confidence=True)
    return pfm, conf_pfm, m


def test_outputs_equal_the_cli_and_the_model(node, robot, pair, tmp_path):
    left, right = pair[0], pair[1]
    h, w = left.shape[:2]
    pfm, conf_pfm, ref = _reference(pair, tmp_path)
    s = robot.next_stamp()
    robot.publish(s, left, right)
    disp_msg, cloud_msg, conf_msg = robot.wait_outputs(s)

    # DisparityImage: header, geometry, range, the image itself
    assert disp_msg.header.frame_id == FRAME and disp_msg.image.header.stamp == s
    assert np.float32(disp_msg.f) == np.float32(FX)
    assert np.float32(disp_msg.t) == np.float32(BASELINE)
    assert (disp_msg.min_disparity, disp_msg.max_disparity) == (0.0, 127.0)   # the bundled model: maxdisp 128
    vw = disp_msg.valid_window
    assert (vw.x_offset, vw.y_offset, vw.width, vw.height) == (0, 0, w, h)
    img = disp_msg.image
    assert (img.encoding, img.width, img.height, img.step, img.is_bigendian) == ("32FC1", w, h, 4 * w, 0)
    d = core.float_image_from_fields(img)
    # The same library on the same device and input: measured max |d - PFM| = 0 and |d - Model| = 0
    # (bitwise equal; 2026-12-24, PoCL 3.1 on the 2-core AMD EPYC); the bar allows float rounding only.
    ok, mx, _ = pyconf.allclose(d, pfm, atol=1e-5, rtol=1e-6)
    ok2, mx2, _ = pyconf.allclose(d, ref.disparity, atol=1e-5, rtol=1e-6)
    print(f"max |disparity - PFM| {mx:.3g} px, |disparity - Model| {mx2:.3g} px")
    assert ok, f"disparity vs dvanet_cl's PFM: max |diff| {mx}"
    assert ok2, f"disparity vs dvanet.Model: max |diff| {mx2}"
    assert np.all(np.isfinite(d)) and d.min() >= 0.0

    # confidence: 32FC1 in [0, 1], the CLI's / the model's (measured max |diff| 0 against both)
    assert (conf_msg.encoding, conf_msg.width, conf_msg.height) == ("32FC1", w, h)
    c = core.float_image_from_fields(conf_msg)
    print(f"max |confidence - PFM| {np.max(np.abs(c - conf_pfm)):.3g}, - Model {np.max(np.abs(c - ref.confidence)):.3g}")
    assert pyconf.allclose(c, conf_pfm, atol=1e-6)[0] and pyconf.allclose(c, ref.confidence, atol=1e-6)[0]

    # PointCloud2: layout, one point per pixel of positive disparity, z = f B / d, x, y, colour
    assert cloud_msg.header.frame_id == FRAME and cloud_msg.header.stamp == s
    pts = core.cloud_from_fields(cloud_msg)
    assert cloud_msg.height == 1 and cloud_msg.is_dense and cloud_msg.row_step == 16 * cloud_msg.width
    keep = d > 0
    assert pts.size == int(keep.sum()) and pts.size > 0.9 * w * h
    z = pts["z"].astype(np.float64)
    u = np.rint(pts["x"] * FX / z + (w - 1) / 2.0).astype(int)
    v = np.rint(pts["y"] * FX / z + (h - 1) / 2.0).astype(int)
    vv, uu = np.nonzero(keep)
    assert np.array_equal(u, uu) and np.array_equal(v, vv)   # row-major, invalid pixels dropped
    # float32 z against f B / d in float64: measured max relative error 5.95e-8 (float32's rounding,
    # 2^-24 = 5.96e-8, at most); bar 2x that
    zf = FX * BASELINE / d[vv, uu].astype(np.float64)
    print(f"max relative |z - f B / d| {np.max(np.abs(z - zf) / zf):.3g}")
    ok, mx, _ = pyconf.allclose(z, zf, atol=0, rtol=1.2e-7)
    assert ok, f"z vs f B / d: max |diff| {mx} m"
    rgb = pts["rgb"]
    assert np.array_equal(np.stack([(rgb >> 16) & 255, (rgb >> 8) & 255, rgb & 255], -1), left[vv, uu])


def test_every_encoding_gives_the_same_disparity(node, robot, pair):
    """bgr8 / bgra8 / rgba8 of the pair: the rgb8 disparity exactly; mono8 and mono16 (v * 257) of
    one gray version: equal to each other and to the model on the gray pair."""
    import dvanet
    left, right = pair[0], pair[1]
    ref = dvanet.Model(device=DEVICE).run(left, right).disparity
    alpha = np.full(left.shape[:2] + (1,), 255, np.uint8)
    cases = {"bgr8": (left[:, :, ::-1], right[:, :, ::-1]),
             "bgra8": (np.concatenate([left[:, :, ::-1], alpha], 2), np.concatenate([right[:, :, ::-1], alpha], 2)),
             "rgba8": (np.concatenate([left, alpha], 2), np.concatenate([right, alpha], 2))}
    for enc, (l, r) in cases.items():
        s = robot.next_stamp()
        robot.publish(s, l, r, encoding=enc)
        (m,) = robot.wait_outputs(s, kinds=("disparity",))
        assert np.array_equal(core.float_image_from_fields(m.image), ref), enc
    gl, gr = left[:, :, 1].copy(), right[:, :, 1].copy()
    gref = dvanet.Model(device=DEVICE).run(gl, gr).disparity
    for enc, (l, r) in {"mono8": (gl, gr), "mono16": (gl.astype(np.uint16) * 257, gr.astype(np.uint16) * 257)}.items():
        s = robot.next_stamp()
        robot.publish(s, l, r, encoding=enc)
        (m,) = robot.wait_outputs(s, kinds=("disparity",))
        assert np.array_equal(core.float_image_from_fields(m.image), gref), enc


def test_burst_gives_the_newest_pair_and_counts_the_dropped(node, robot, pair):
    left, right = pair[0], pair[1]
    before = robot.stable_diag()
    n = 8
    stamps = []
    for _ in range(n):   # ~5 ms apart; one pair takes the device ~0.5 s
        s = robot.next_stamp()
        stamps.append(s)
        robot.publish(s, left, right)
        time.sleep(0.005)
    newest = robot.ns(stamps[-1])
    robot.wait_outputs(stamps[-1])
    after = robot.stable_diag()
    processed = after["frames_processed"] - before["frames_processed"]
    dropped = after["frames_dropped"] - before["frames_dropped"]
    with robot.cv:
        answered = sorted(t for t in robot.got["disparity"] if t in {robot.ns(s) for s in stamps})
    print(f"burst of {n}: {processed} processed, {dropped} dropped, answered {len(answered)}")
    assert processed + dropped == n, (before, after)
    assert dropped >= 1 and processed == len(answered) and answered[-1] == newest
    assert after["frames_unpaired"] == before["frames_unpaired"] and after["bad_messages"] == before["bad_messages"]
    assert "mean_latency_ms" in after and float(after["mean_latency_ms"]) > 0 and after["device"]


def test_bad_messages_are_one_error_each_and_the_node_goes_on(node, robot, pair):
    left, right = pair[0], pair[1]
    h, w = left.shape[:2]
    cases = []   # (name, publish(stamp), what the error line names)

    def bad_image(key, **change):
        def pub(s):
            m = image_msg(s, left if key == "left" else right, "rgb8")
            for k, v in change.items():
                setattr(m, k, v)
            robot.publish(s, m if key == "left" else left, m if key == "right" else right)
        return pub

    cases.append(("unsupported encoding", bad_image("left", encoding="yuv422"), "/left/image_rect: encoding:"))
    cases.append(("short data", bad_image("right", data=bytes(w * h * 3 - 1)), "/right/image_rect: data:"))
    cases.append(("step too small", bad_image("right", step=w * 3 - 3), "/right/image_rect: step:"))
    cases.append(("right view of another size",
                  lambda s: robot.publish(s, left, image_msg(s, right[:, :96], "rgb8")), "/right/image_rect: width:"))

    def info_case(is_right, **kw):
        def pub(s):
            m = camera_info(s, w, h, is_right)
            for k, v in kw.items():
                setattr(m, k, v)
            robot.publish(s, left, right, **({"right_info": m} if is_right else {"left_info": m}))
        return pub

    cases.append(("uncalibrated camera_info (P zero)", info_case(True, p=[0.0] * 12), "/right/camera_info: p[0]:"))
    cases.append(("right camera_info with a negative baseline",
                  lambda s: robot.publish(s, left, right, right_info=camera_info(s, w, h, True, baseline=-BASELINE)),
                  "/right/camera_info: p[3]:"))
    cases.append(("camera_info of another size", info_case(False, width=640, height=480), "/left/camera_info: width:"))
    cases.append(("missing left camera_info", lambda s: robot.publish(s, left, right, left_info=False),
                  "no message on /left/camera_info"))
    for name, publish, needle in cases:
        mark = node.mark()
        bad = robot.next_stamp()
        publish(bad)
        time.sleep(0.05)
        good = robot.next_stamp()
        robot.publish(good, left, right)
        robot.wait_outputs(good, kinds=("disparity",))
        assert node.proc.poll() is None, f"{name}: the node exited:\n{node.text()}"
        with robot.cv:
            assert robot.ns(bad) not in robot.got["disparity"], f"{name}: the bad set was answered"
        log = node.log_since(mark)
        errors = [ln for ln in log.splitlines() if "[ERROR]" in ln]
        assert len(errors) == 1 and needle in errors[0], f"{name}: expected one error naming '{needle}', got:\n{log}"


def test_example_folder_player(node, pair, tmp_path):
    """examples/ros_play_folder.py (a separate plain rclpy process, as a camera driver) plays a
    folder of two pairs; both come back (--report waits for each DisparityImage)."""
    import shutil
    import subprocess
    import sys
    for side, src in (("L", pair[2]), ("R", pair[3])):
        (tmp_path / side).mkdir()
        for name in ("a.png", "b.png"):
            shutil.copy(src, tmp_path / side / name)
    player = os.path.join(pyconf.REPO, "examples", "ros_play_folder.py")
    r = subprocess.run([sys.executable, player, "--left-dir", str(tmp_path / "L"), "--right-dir", str(tmp_path / "R"),
                        "--focal", str(FX), "--baseline", str(BASELINE), "--rate", "0", "--report", "--timeout", "60"],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "a.png: 128x96, disparity after" in r.stdout and "b.png: 128x96, disparity after" in r.stdout, r.stdout
    assert "2 pairs answered" in r.stdout, r.stdout


def test_sigint_ends_the_node_cleanly(node):
    node.proc.send_signal(signal.SIGINT)
    rc = node.proc.wait(30)
    text = node.text()
    assert rc == 0, f"exit status {rc} after SIGINT:\n{text}"
    assert "shutting down" in text and "Traceback" not in text, text
    assert "context is invalid" not in text, text   # the node logged and published before rclpy went down
