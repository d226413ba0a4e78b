"""dvanet-ros with -p lr_check:=1 -p min_confidence:=0.3 -p slop:=0.02: the invalid pixels of
dvanet.Model with the same options are min_disparity - 1 in the DisparityImage and absent from the
point cloud; the valid ones equal the model's; sets whose four stamps differ by up to 15 ms are
paired (approximate pairing), a right image 40 ms off is not."""
import time

import numpy as np

from conftest import BASELINE, DEVICE, FX, pyconf

from dvanet.ros import core

NODE_ARGS = ["-p", "lr_check:=1", "-p", "min_confidence:=0.3", "-p", "slop:=0.02"]


def _offset(stamp, ms):
    from builtin_interfaces.msg import Time
    ns = stamp.sec * 1_000_000_000 + stamp.nanosec + int(ms * 1e6)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _publish_jittered(robot, s, left, right, right_ms, linfo_ms, rinfo_ms):
    from conftest import camera_info, image_msg
    h, w = left.shape[:2]
    robot.pub["left"].publish(image_msg(s, left, "rgb8"))
    robot.pub["right"].publish(image_msg(_offset(s, right_ms), right, "rgb8"))
    robot.pub["left_info"].publish(camera_info(_offset(s, linfo_ms), w, h, False))
    robot.pub["right_info"].publish(camera_info(_offset(s, rinfo_ms), w, h, True))


def test_invalid_pixels_and_approximate_pairing(node, robot, pair):
    import dvanet
    left, right = pair[0], pair[1]
    ref = dvanet.Model(device=DEVICE).run(left, right, lr_check=1.0, min_confidence=0.3).disparity
    invalid = ~np.isfinite(ref)
    assert 0 < invalid.sum() < ref.size   # the options do invalidate some pixels of this pair
    s = robot.next_stamp()
    _publish_jittered(robot, s, left, right, right_ms=15, linfo_ms=-12, rinfo_ms=7)
    disp_msg, cloud_msg = robot.wait_outputs(s, kinds=("disparity", "points2"))
    d = core.float_image_from_fields(disp_msg.image)
    assert disp_msg.min_disparity == 0.0
    assert np.all(d[invalid] == -1.0)                   # min_disparity - 1
    # measured max |diff| 0 on the valid pixels (2026-12-24, PoCL), bar float rounding
    ok, mx, _ = pyconf.allclose(d[~invalid], ref[~invalid], atol=1e-5, rtol=1e-6)
    print(f"{int(invalid.sum())} of {ref.size} pixels invalid; valid ones: max |d - Model| {mx:.3g} px")
    assert ok
    pts = core.cloud_from_fields(cloud_msg)
    assert pts.size == int((~invalid & (ref > 0)).sum())
    assert np.all(np.isfinite(pts["z"])) and np.all(pts["z"] > 0)
    assert np.isclose(float(np.min(pts["z"])), FX * BASELINE / float(np.max(ref[~invalid])), rtol=1.2e-7)

    # a right image 40 ms from the left one (slop 20 ms) never pairs; the next good set is answered
    mark = node.mark()
    bad = robot.next_stamp()
    _publish_jittered(robot, bad, left, right, right_ms=40, linfo_ms=0, rinfo_ms=0)
    time.sleep(0.05)
    good = robot.next_stamp()
    _publish_jittered(robot, good, left, right, right_ms=-19, linfo_ms=0, rinfo_ms=19)
    robot.wait_outputs(good, kinds=("disparity",))
    with robot.cv:
        assert robot.ns(bad) not in robot.got["disparity"]
    log = node.log_since(mark)
    assert "/left/image_rect: header.stamp" in log and "no message on /right/image_rect within slop 0.02 s" in log, log


def test_bad_parameters_exit_with_status_2(tmp_path):
    """A bad parameter is one error line naming it, exit status 2, before any model is loaded (max_memory:
    refused by dvanet.Model's parser, before the weights are read)."""
    import os
    import subprocess
    import sys
    env = dict(os.environ, RCUTILS_COLORIZED_OUTPUT="0", ROS_LOG_DIR=str(tmp_path))
    for args, needle in ((["-p", "maxdisp:=65"], "parameter maxdisp: 65 is not a multiple of 64"),
                         (["-p", "device:=no-such-platform"], "parameter device 'no-such-platform'"),
                         (["-p", "scale:=0"], "parameter scale: 0.0 must be > 0.0"),
                         (["-p", "weights:=/nonexistent.safetensors"], "parameter weights: /nonexistent"),
                         (["-p", "reliability:=sometimes"], "parameter reliability: 'sometimes'"),
                         (["-p", "max_memory:=12X"], "max_memory '12X': expected a memory size")):
        r = subprocess.run([sys.executable, "-m", "dvanet.ros", "--ros-args", *args], capture_output=True,
                           text=True, env=env, timeout=60)
        out = r.stdout + r.stderr
        assert r.returncode == 2 and needle in out and "Traceback" not in out, (args, r.returncode, out)
