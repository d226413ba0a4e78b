"""Fixtures of the ROS 2 suite (tests/ros; .ci/run stage 1e runs it in a venv with `dvanet[ros]`).

The node under test runs as its own process (`python -m dvanet.ros`); this process is the robot's
side: a plain rclpy node that publishes the rectified pair and its camera_infos and subscribes to the
outputs. Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a random
ROS_DOMAIN_ID, set before rclpy starts. Nothing here skips: without rclpy the suite fails to import.

Environment: DVANET_TEST_DEVICE and DVANET_BUILD_DIR as for tests/python (its conftest's helpers
are reused).
"""
import importlib.util
import os
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location("dvanet_py_conftest", os.path.join(HERE, "..", "python", "conftest.py"))
pyconf = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pyconf)

# Before rclpy is imported anywhere in this process: discovery limited to this machine, a domain of
# our own (0..101 are the ids whose ports Fast DDS computes without overlap for a few participants).
DOMAIN_ID = os.environ.get("DVANET_TEST_ROS_DOMAIN_ID") or str(random.SystemRandom().randint(1, 101))
os.environ["ROS_DOMAIN_ID"] = DOMAIN_ID
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

import rclpy  # noqa: E402  (fails, not skips, where the [ros] extra is missing)
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2  # noqa: E402
from stereo_msgs.msg import DisparityImage  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402

DATA = pyconf.DATA
DEVICE = pyconf.DEVICE
FX = 100.0          # px, both rectified cameras
BASELINE = 0.12     # m: right P[0,3] = -FX * BASELINE
FRAME = "stereo_left_optical_frame"
START_TIMEOUT = 300.0   # s: model load + (cold cache) kernel compilation on PoCL
ANSWER_TIMEOUT = 60.0   # s for one pair's outputs


def camera_info(stamp, w, h, right, fx=FX, baseline=BASELINE, cx=None, cy=None):
    m = CameraInfo()
    m.header.stamp = stamp
    m.header.frame_id = FRAME
    m.width, m.height = w, h
    m.distortion_model = "plumb_bob"
    m.d = [0.0] * 5
    cx = (w - 1) / 2.0 if cx is None else cx
    cy = (h - 1) / 2.0 if cy is None else cy
    m.k = [fx, 0.0, cx, 0.0, fx, cy, 0.0, 0.0, 1.0]
    m.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    m.p = [fx, 0.0, cx, -fx * baseline if right else 0.0, 0.0, fx, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return m


def image_msg(stamp, array, encoding):
    """sensor_msgs/Image of an HxW / HxWxC uint8 or uint16 array (mono16 little-endian)."""
    a = np.ascontiguousarray(array)
    m = Image()
    m.header.stamp = stamp
    m.header.frame_id = FRAME
    m.height, m.width = int(a.shape[0]), int(a.shape[1])
    m.encoding = encoding
    m.is_bigendian = 0
    m.step = int(a.strides[0])
    m.data = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
    return m


class Robot:
    """The test's plain rclpy node: publishes the four inputs, collects the three outputs (by stamp)
    and the node's diagnostics."""
    count = 0

    def __init__(self):
        Robot.count += 1
        self.node = Node(f"dvanet_test_robot_{os.getpid()}_{Robot.count}")
        q = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = {
            "left": self.node.create_publisher(Image, "left/image_rect", q),
            "right": self.node.create_publisher(Image, "right/image_rect", q),
            "left_info": self.node.create_publisher(CameraInfo, "left/camera_info", q),
            "right_info": self.node.create_publisher(CameraInfo, "right/camera_info", q),
        }
        self.cv = threading.Condition()
        self.got = {"disparity": {}, "points2": {}, "confidence": {}}
        self.diag = []  # (monotonic time, {key: value}) of the node's status
        self.subs = [
            self.node.create_subscription(DisparityImage, "disparity", lambda m: self._keep("disparity", m), q),
            self.node.create_subscription(PointCloud2, "points2", lambda m: self._keep("points2", m), q),
            self.node.create_subscription(Image, "confidence", lambda m: self._keep("confidence", m), q),
            self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10),
        ]
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.stamp_sec = 1000
        self.node_under_test = None

    def _spin(self):
        try:
            self.ex.spin()
        except Exception:  # shutdown
            pass

    def _keep(self, kind, m):
        with self.cv:
            t = m.header.stamp
            self.got[kind][t.sec * 1_000_000_000 + t.nanosec] = m
            self.cv.notify_all()

    def _on_diag(self, m):
        for s in m.status:   # only the node under test's (another run in the same domain has another name)
            if s.name == f"{self.node_under_test}: stereo":
                with self.cv:
                    self.diag.append((time.monotonic(), {kv.key: kv.value for kv in s.values}))
                    self.cv.notify_all()

    def next_stamp(self):
        self.stamp_sec += 1
        from builtin_interfaces.msg import Time
        return Time(sec=self.stamp_sec, nanosec=500_000_000)

    @staticmethod
    def ns(stamp):
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    def publish(self, stamp, left, right, encoding="rgb8", left_info=True, right_info=True, **info_kw):
        """Publishes one set; *_info: True (the default camera_info), False (none) or a CameraInfo."""
        h, w = (left if isinstance(left, np.ndarray) else right).shape[:2]
        for key, arr in (("left", left), ("right", right)):
            if isinstance(arr, Image):
                self.pub[key].publish(arr)
            else:
                self.pub[key].publish(image_msg(stamp, arr, encoding))
        for key, v, is_right in (("left_info", left_info, False), ("right_info", right_info, True)):
            if v is True:
                self.pub[key].publish(camera_info(stamp, w, h, is_right, **info_kw))
            elif v is not False:
                self.pub[key].publish(v)

    def wait_for(self, pred, timeout, what):
        end = time.monotonic() + timeout
        with self.cv:
            while not pred():
                left = end - time.monotonic()
                assert left > 0, f"timed out after {timeout:.0f} s waiting for {what}"
                self.cv.wait(min(left, 0.5))

    def wait_outputs(self, stamp, kinds=("disparity", "points2", "confidence"), timeout=ANSWER_TIMEOUT):
        t = self.ns(stamp)
        self.wait_for(lambda: all(t in self.got[k] for k in kinds), timeout, f"{kinds} of stamp {stamp.sec}")
        with self.cv:
            return [self.got[k][t] for k in kinds]

    def stable_diag(self, quiet=1.5, timeout=30.0):
        """The node's counters once no output has arrived for `quiet` s and a diagnostics message
        newer than that was received (the counters are taken after the outputs are published)."""
        with self.cv:
            t0 = time.monotonic()
        self.wait_for(lambda: bool(self.diag) and self.diag[-1][0] > t0 + quiet, timeout, "a diagnostics message")
        with self.cv:
            d = self.diag[-1][1]
        return {k: (int(v) if v.lstrip("-").isdigit() else v) for k, v in d.items()}

    def close(self):
        self.ex.shutdown(timeout_sec=2)
        self.node.destroy_node()


class NodeProcess:
    """`python -m dvanet.ros` with its log in a file; log_since() reads what it wrote after a mark."""

    count = 0

    def __init__(self, tmp, args=()):
        NodeProcess.count += 1
        self.name = f"dvanet_stereo_test_{os.getpid()}_{NodeProcess.count}"
        self.log_path = os.path.join(str(tmp), "node.log")
        env = dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0",
                   RCUTILS_LOGGING_BUFFERED_STREAM="0", ROS_LOG_DIR=os.path.join(str(tmp), "roslog"))
        self.log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "dvanet.ros", "--ros-args", "-r", f"__node:={self.name}", "-p", f"device:={DEVICE}",
             *args],
            stdout=self.log, stderr=subprocess.STDOUT, env=env, cwd=str(tmp))

    def text(self):
        with open(self.log_path, "rb") as f:
            return f.read().decode(errors="replace")

    def mark(self):
        return len(self.text())

    def log_since(self, mark):
        return self.text()[mark:]

    def wait_log(self, needle, timeout):
        end = time.monotonic() + timeout
        while needle not in self.text():
            assert self.proc.poll() is None, f"the node exited ({self.proc.returncode}):\n{self.text()}"
            assert time.monotonic() < end, f"no '{needle}' in the node's log after {timeout:.0f} s:\n{self.text()}"
            time.sleep(0.2)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


@pytest.fixture(scope="session")
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.fixture(scope="session")
def pair():
    """The bundled 128x96 crop of the example pair, uint8 HxWx3 RGB, and its file paths."""
    import dvanet
    d = os.path.join(DATA, "bundled", "crop_128x96")
    lp, rp = os.path.join(d, "left.png"), os.path.join(d, "right.png")
    return dvanet.read_image(lp), dvanet.read_image(rp), lp, rp


@pytest.fixture(scope="module")
def robot(ros):
    r = Robot()
    yield r
    r.close()


@pytest.fixture(scope="module")
def node(request, tmp_path_factory, robot, pair):
    """The node, started and answering: pairs are sent until one comes back (discovery of the
    outputs' subscriptions takes a moment; until then the node computes nothing). A test module's
    NODE_ARGS (a list of --ros-args arguments) are passed to it."""
    p = NodeProcess(tmp_path_factory.mktemp("node"), getattr(request.module, "NODE_ARGS", ()))
    robot.node_under_test = p.name
    try:
        p.wait_log("ready:", START_TIMEOUT)
        left, right = pair[0], pair[1]
        end = time.monotonic() + START_TIMEOUT   # the first pair may build kernels (a cold cache)
        while True:
            s = robot.next_stamp()
            robot.publish(s, left, right)
            try:
                robot.wait_outputs(s, timeout=5.0)
                break
            except AssertionError:
                assert p.proc.poll() is None, f"the node exited ({p.proc.returncode}):\n{p.text()}"
                assert time.monotonic() < end, f"no answer from the node in {START_TIMEOUT:.0f} s:\n{p.text()}"
        yield p
    finally:
        p.stop()
