"""The rclpy layer of dvanet-ros (the help text is dvanet/ros/__init__.py's docstring). Imports
rclpy and the message packages at module level: import it only where the [ros] extra is installed."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Any, List, Optional

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField
from stereo_msgs.msg import DisparityImage

try:  # optional: ros-diagnostic-msgs is in the [ros] extra; without it the figures go to the log
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
except ImportError:  # pragma: no cover
    DiagnosticArray = None

import dvanet

from . import core

PARAMS = (  # name, default, description
    ("device", 0, "OpenCL device: index, or part of a platform / device name"),
    ("weights", "", ".safetensors or .ckpt; empty = the bundled model"),
    ("maxdisp", 0, "disparity range, a multiple of 64; 0 = the model's own"),
    ("precision", "fp32", "fp32 | fp16"),
    ("scale", 1.0, "network scale, 0 < scale <= 1"),
    ("max_memory", "", "device memory budget (512M, 1G; bytes); larger pairs run in blended tiles; empty = none"),
    ("min_confidence", 0.0, "pixels of lower confidence are invalid"),
    ("lr_check", 0.0, "left-right check tolerance in px, 0 = off"),
    ("queue_size", 5, "messages kept per input while pairing; QoS depth"),
    ("slop", 0.0, "seconds; 0 = exact stamp pairing"),
    ("reliability", "reliable", "input QoS reliability: reliable | best_effort"),
)
DROP_LOG_PERIOD = 5.0
ERROR_LOG_PERIOD = 5.0


class StartupError(Exception):
    def __init__(self, message: str, status: int):
        super().__init__(message)
        self.status = status


class _Job:
    __slots__ = ("stamp", "header", "left", "right", "geo", "t0", "want")

    def __init__(self, stamp, header, left, right, geo, t0, want):
        self.stamp, self.header, self.left, self.right, self.geo, self.t0, self.want = \
            stamp, header, left, right, geo, t0, want


class _Bad:
    """Stands in the pairing queue for a message already reported as bad, so that its set completes
    (and is discarded quietly) instead of being reported a second time as a missing partner."""
    __slots__ = ()


class StereoNode(Node):
    def __init__(self, node_name: str = "dvanet_stereo"):
        super().__init__(node_name)
        for name, default, desc in PARAMS:
            self.declare_parameter(name, default, ParameterDescriptor(description=desc, dynamic_typing=True))
        self._read_parameters()
        self.add_on_set_parameters_callback(self._refuse_changes)
        try:
            self.model = dvanet.Model(self.weights, device=self.device_index,
                                      maxdisp=self.maxdisp or None, scale=self.scale, precision=self.precision,
                                      max_memory=self.max_memory)
        except dvanet.DeviceError as e:
            raise StartupError(f"the model could not be set up on device {self.device_index}: {e}", 3)
        except dvanet.Error as e:  # InputError, WeightsError: a parameter's fault
            raise StartupError(f"the model could not be loaded: {e}", 2)
        self.stats = core.Stats()
        self.sync = core.StereoSync(int(round(self.slop * 1e9)), self.queue_size)
        self._sync_lock = threading.Lock()
        self._errors = core.RateLimiter(ERROR_LOG_PERIOD)
        self.slot = core.LatestSlot()
        self._closing = False

        qin = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.queue_size,
                         reliability=(ReliabilityPolicy.RELIABLE if self.reliability == "reliable"
                                      else ReliabilityPolicy.BEST_EFFORT),
                         durability=DurabilityPolicy.VOLATILE)
        qout = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.queue_size,
                          reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.sub_left = self.create_subscription(Image, "left/image_rect", lambda m: self._on_image(core.LEFT, m), qin)
        self.sub_right = self.create_subscription(Image, "right/image_rect", lambda m: self._on_image(core.RIGHT, m), qin)
        self.sub_linfo = self.create_subscription(CameraInfo, "left/camera_info",
                                                  lambda m: self._on_info(core.LEFT_INFO, m), qin)
        self.sub_rinfo = self.create_subscription(CameraInfo, "right/camera_info",
                                                  lambda m: self._on_info(core.RIGHT_INFO, m), qin)
        self.topics = {core.LEFT: self.sub_left.topic_name, core.RIGHT: self.sub_right.topic_name,
                       core.LEFT_INFO: self.sub_linfo.topic_name, core.RIGHT_INFO: self.sub_rinfo.topic_name}
        self.pub_disp = self.create_publisher(DisparityImage, "disparity", qout)
        self.pub_points = self.create_publisher(PointCloud2, "points2", qout)
        self.pub_conf = self.create_publisher(Image, "confidence", qout)
        self.pub_diag = (self.create_publisher(DiagnosticArray, "/diagnostics", 10)
                         if DiagnosticArray is not None else None)

        self._drop_logged = (0, time.monotonic())
        self.create_timer(1.0, self._on_timer)
        self.worker = threading.Thread(target=self._work, name="dvanet-worker", daemon=True)
        self.worker.start()
        dev = self.model.device
        self.get_logger().info(
            f"ready: device {dev.index} '{dev.name}' ({dev.platform}), weights {self.model.weights}, "
            f"maxdisp {self.model.maxdisp}, precision {self.precision}, scale {self.scale}; "
            f"in: {', '.join(self.topics[s] for s in core.STREAMS)}; out: {self.pub_disp.topic_name}, "
            f"{self.pub_points.topic_name}, {self.pub_conf.topic_name}")

    # -- parameters ------------------------------------------------------------------------------
    def _read_parameters(self) -> None:
        g = {name: self.get_parameter(name).value for name, _, _ in PARAMS}
        try:
            self.device_index = core.resolve_device(g["device"], dvanet.list_devices())
        except dvanet.DeviceError as e:
            raise StartupError(f"parameter device: {e}", 3)
        except ValueError as e:
            raise StartupError(f"parameter {e}", 2)
        try:
            if not isinstance(g["weights"], str):
                raise ValueError(f"parameter weights: {g['weights']!r} is not a path")
            self.weights = g["weights"] or None
            if self.weights is not None and not os.path.isfile(self.weights):
                raise ValueError(f"parameter weights: {self.weights}: no such file")
            self.maxdisp = core.as_number("maxdisp", g["maxdisp"], int, lo=0)
            if self.maxdisp % 64:
                raise ValueError(f"parameter maxdisp: {self.maxdisp} is not a multiple of 64")
            if g["precision"] not in ("fp32", "fp16"):
                raise ValueError(f"parameter precision: {g['precision']!r}; fp32 or fp16")
            self.precision = g["precision"]
            self.scale = core.as_number("scale", g["scale"], float, lo=0.0, hi=1.0, lo_open=True)
            mm = g["max_memory"]
            if isinstance(mm, bool) or not isinstance(mm, (int, str)):
                raise ValueError(f"parameter max_memory: {mm!r}; a size such as 1G, or bytes")
            self.max_memory = mm if mm not in ("", 0) else None  # parsed (and refused) by dvanet.Model
            self.min_confidence = core.as_number("min_confidence", g["min_confidence"], float, lo=0.0, hi=1.0)
            self.lr_check = core.as_number("lr_check", g["lr_check"], float, lo=0.0)
            self.queue_size = core.as_number("queue_size", g["queue_size"], int, lo=1)
            self.slop = core.as_number("slop", g["slop"], float, lo=0.0)
            if g["reliability"] not in ("best_effort", "reliable"):
                raise ValueError(f"parameter reliability: {g['reliability']!r}; reliable or best_effort")
            self.reliability = g["reliability"]
        except ValueError as e:
            raise StartupError(str(e), 2)

    def _refuse_changes(self, params: List[Any]) -> SetParametersResult:
        names = ", ".join(p.name for p in params)
        return SetParametersResult(successful=False,
                                   reason=f"{names}: read at start only; restart the node to change it")

    # -- input -----------------------------------------------------------------------------------
    def _error(self, topic: str, field: str, text: str) -> None:
        ok, held = self._errors.allow((topic, field))
        if ok:
            more = f" ({held} more like it in the last {ERROR_LOG_PERIOD:g} s)" if held else ""
            self.get_logger().error(text + more)

    def _bad(self, e: core.MessageError) -> None:
        self.stats.add("bad")
        self._error(e.topic, e.field, f"{e}; message dropped")

    def _on_image(self, stream: int, msg: Image) -> None:
        topic = self.topics[stream]
        try:
            item: Any = core.image_from_msg(msg, topic)
        except core.MessageError as e:
            self._bad(e)
            item = _Bad()
        self._add(stream, msg, (item, msg.header))

    def _on_info(self, stream: int, msg: CameraInfo) -> None:
        try:
            item: Any = core.camera_from_info(msg, self.topics[stream])
        except core.MessageError as e:
            self._bad(e)
            item = _Bad()
        self._add(stream, msg, (item, msg.header))

    def _stamp_text(self, ns: int) -> str:
        return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"

    def _add(self, stream: int, msg: Any, item: Any) -> None:
        t = core.stamp_ns(msg.header.stamp)
        with self._sync_lock:
            got, dropped = self.sync.add(stream, t, item)
        for u in dropped:
            # A lost frame is reported once: by its left image (naming the partners that were
            # missing), or by its right image when no left image came; camera_infos without
            # images, and second messages with one stamp, are not frames.
            if u.reason == "replaced" or u.stream in (core.LEFT_INFO, core.RIGHT_INFO):
                continue
            if u.reason != "stale" and u.stream == core.RIGHT and core.LEFT not in u.missing:
                continue
            self.stats.add("unpaired")
            topic = self.topics[u.stream]
            within = "with this stamp" if self.sync.slop_ns == 0 else f"within slop {self.slop:g} s"
            if u.reason == "stale":
                why = "not newer than the stamp of the last pair (out of order or repeated)"
            elif u.missing:
                why = f"no message on {', '.join(self.topics[s] for s in u.missing)} {within}"
            else:
                why = f"no partner ({u.reason})"
            self._error(topic, "header.stamp", f"{topic}: header.stamp {self._stamp_text(u.stamp)}: {why}; frame dropped")
        if got is not None:
            self._on_set(*got)

    def _on_set(self, stamp: int, items: List[Any]) -> None:
        (left, lhdr), (right, _), (linfo, _), (rinfo, _) = items
        if any(isinstance(x, _Bad) for x in (left, right, linfo, rinfo)):
            return  # reported when it arrived
        want = (self.pub_disp.get_subscription_count() > 0, self.pub_points.get_subscription_count() > 0,
                self.pub_conf.get_subscription_count() > 0)
        if not any(want):
            self.stats.add("idle")
            return
        try:
            if (right.width, right.height) != (left.width, left.height):
                field = "width" if right.width != left.width else "height"
                raise core.MessageError(self.topics[core.RIGHT], field,
                                        f"{right.width}x{right.height}, the left image is {left.width}x{left.height}")
            geo = core.stereo_geometry(linfo, rinfo, self.topics[core.LEFT_INFO], self.topics[core.RIGHT_INFO],
                                       left.width, left.height)
        except core.MessageError as e:
            self._bad(e)
            return
        if self.slot.put(_Job(stamp, lhdr, left, right, geo, time.monotonic(), want)) is not None:
            self.stats.add("dropped")

    # -- work ------------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            job = self.slot.take()
            if job is None:
                return
            try:
                self._process(job)
            except Exception as e:  # the node goes on; one error line per kind, rate-limited
                if self._closing:
                    return
                self.stats.add("failed")
                self._error("model", type(e).__name__, f"pair {self._stamp_text(job.stamp)} failed: "
                            f"{type(e).__name__}: {e}")

    def _process(self, job: _Job) -> None:
        want_disp, want_points, want_conf = job.want
        l, r, bgr = core.model_inputs(job.left, job.right)
        res = self.model.run(l, r, bgr=bgr, confidence=want_conf, min_confidence=self.min_confidence,
                             lr_check=self.lr_check)
        if self._closing:
            return
        geo = job.geo
        dmin, dmax = core.disparity_range(self.model.maxdisp, self.scale, geo.doffs)
        disp = core.ros_disparity(res.disparity, geo.doffs, dmin)
        if want_disp and self.pub_disp.get_subscription_count() > 0:
            m = DisparityImage()
            m.header = job.header
            m.image = self._image(job.header, disp)
            m.f, m.t = float(geo.f), float(geo.t)
            m.valid_window.x_offset, m.valid_window.y_offset = 0, 0
            m.valid_window.width, m.valid_window.height = job.left.width, job.left.height
            m.min_disparity, m.max_disparity = float(dmin), float(dmax)
            m.delta_d = 1.0 / 256.0
            self.pub_disp.publish(m)
        if want_points and self.pub_points.get_subscription_count() > 0:
            pts = core.point_cloud(disp, core.to_rgb8(job.left), geo, dmin)
            f = core.cloud_fields(pts)
            m = PointCloud2()
            m.header = job.header
            m.height, m.width = f["height"], f["width"]
            m.fields = [PointField(name=n, offset=o, datatype=t, count=c) for n, o, t, c in f["fields"]]
            m.is_bigendian, m.point_step, m.row_step = f["is_bigendian"], f["point_step"], f["row_step"]
            m.data = f["data"]
            m.is_dense = f["is_dense"]
            self.pub_points.publish(m)
        if want_conf and res.confidence is not None and self.pub_conf.get_subscription_count() > 0:
            self.pub_conf.publish(self._image(job.header, res.confidence))
        self.stats.done(time.monotonic() - job.t0, res.total_ms)

    @staticmethod
    def _image(header: Any, array: Any) -> Image:
        f = core.image_fields(array)
        m = Image()
        m.header = header
        m.height, m.width, m.encoding = f["height"], f["width"], f["encoding"]
        m.is_bigendian, m.step, m.data = f["is_bigendian"], f["step"], f["data"]
        return m

    # -- diagnostics -----------------------------------------------------------------------------
    def _on_timer(self) -> None:
        s = self.stats.snapshot()
        s["dropped"] = self.slot.dropped
        n, t = self._drop_logged
        now = time.monotonic()
        if s["dropped"] > n and now - t >= DROP_LOG_PERIOD:
            self.get_logger().warn(f"dropped {s['dropped'] - n} older pair(s) in the last {now - t:.0f} s: the device "
                                   f"is slower than the input, the newest pair is processed "
                                   f"({s['processed']} processed, {s['dropped']} dropped in all)")
            self._drop_logged = (s["dropped"], now)
        dev = self.model.device
        values = {"frames_processed": s["processed"], "frames_dropped": s["dropped"],
                  "frames_unpaired": s["unpaired"], "bad_messages": s["bad"], "failed_runs": s["failed"],
                  "skipped_no_subscriber": s["idle"], "mean_latency_ms": round(s["mean_latency_ms"], 3),
                  "recent_latency_ms": round(s["recent_latency_ms"], 3),
                  "mean_device_ms": round(s["mean_device_ms"], 3), "device": dev.name, "platform": dev.platform,
                  "device_index": dev.index, "maxdisp": self.model.maxdisp, "precision": self.precision,
                  "scale": self.scale}
        if self.pub_diag is None:  # no diagnostic_msgs (not the [ros] extra): the figures go to the log
            if self._errors.allow(("diagnostics", "log"))[0] and s["processed"]:
                self.get_logger().info("; ".join(f"{k} {v}" for k, v in values.items()))
            return
        st = DiagnosticStatus()
        st.name = f"{self.get_name()}: stereo"
        st.hardware_id = f"{dev.platform} / {dev.name}"
        st.level = DiagnosticStatus.WARN if (s["bad"] or s["failed"]) else DiagnosticStatus.OK
        st.message = (f"{s['processed']} pairs processed, {s['dropped']} dropped, "
                      f"mean latency {s['mean_latency_ms']:.1f} ms")
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        a = DiagnosticArray()
        a.header.stamp = self.get_clock().now().to_msg()
        a.status = [st]
        self.pub_diag.publish(a)

    def close(self) -> None:
        """Stops the worker after the pair it is on."""
        self._closing = True
        self.slot.close()
        self.worker.join(timeout=120)


def main(argv: Optional[List[str]] = None) -> int:
    """Runs the node until SIGINT / SIGTERM; returns the exit status (argv: sys.argv's form)."""
    args = list(sys.argv if argv is None else argv)
    # Our own SIGINT / SIGTERM handling (not rclpy's, which shuts the context down at once): the
    # executor stops, the worker finishes the pair it is on, then the node and the context go.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()
    old_handlers = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        try:
            node = StereoNode()
        except StartupError as e:
            rclpy.logging.get_logger("dvanet_stereo").error(str(e))
            return e.status
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        try:
            while not stop.is_set() and rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        node.get_logger().info("shutting down")
        ex.remove_node(node)
        return 0
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in old_handlers.items():
            signal.signal(s, h)
