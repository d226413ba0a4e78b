"""The ROS-free logic of the `dvanet-ros` node: message <-> NumPy conversion, camera_info geometry,
stamp pairing, point-cloud packing, the one-slot work queue, statistics and log rate limiting.

Nothing here imports rclpy: every function reads messages by attribute (`msg.encoding`, `info.p`,
...), so the ROS message classes and any object with the same fields (a SimpleNamespace in the
tests) are accepted alike. The node (dvanet/ros/node.py) is the thin rclpy layer around this.

Conventions (ROS REP 104 / sensor_msgs, stereo_msgs):
- images: `mono8`, `mono16`, `rgb8`, `bgr8`, `rgba8`, `bgra8` (and `8UC1` / `16UC1` as mono);
  `step` bytes a row, `data` exactly `step * height` bytes; `is_bigendian` matters for 16-bit only.
- projection matrix P (3x4, row-major, 12 numbers) of the rectified cameras: fx = P[0,0],
  fy = P[1,1], cx = P[0,2], cy = P[1,2]; the right camera's P[0,3] = -fx * B, so the baseline is
  T = -P[0,3] / P[0,0] in P's unit (metres in ROS). `binning_x/y` and `roi` of a camera_info are
  applied to P as ROS's image_geometry conventions say (cx -= roi.x_offset, then / binning).
- stereo_msgs/DisparityImage: d = x_l - x_r - (cx_l - cx_r), Z = f * T / d; every disparity below
  `min_disparity` is invalid (this node writes `min_disparity - 1` there).
- sensor_msgs/PointCloud2 with fields x, y, z, rgb (float32 at offsets 0, 4, 8, 12, point_step 16,
  little-endian), rgb = the uint32 (r << 16) | (g << 8) | b read as a float32.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable, Dict, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

ENCODINGS: Dict[str, Tuple[int, Any]] = {
    "mono8": (1, np.uint8),
    "mono16": (1, np.uint16),
    "rgb8": (3, np.uint8),
    "bgr8": (3, np.uint8),
    "rgba8": (4, np.uint8),
    "bgra8": (4, np.uint8),
    "8UC1": (1, np.uint8),    # single-channel OpenCV-type names, as some drivers label mono images
    "16UC1": (1, np.uint16),
}
MIN_SIZE = 32  # the model's smallest input side

# sensor_msgs/PointField datatype codes
POINTFIELD_FLOAT32 = 7
CLOUD_FIELDS = (("x", 0), ("y", 4), ("z", 8), ("rgb", 12))
CLOUD_POINT_STEP = 16
CLOUD_DTYPE = np.dtype({"names": ["x", "y", "z", "rgb"], "formats": ["<f4", "<f4", "<f4", "<u4"],
                        "offsets": [0, 4, 8, 12], "itemsize": CLOUD_POINT_STEP})


class MessageError(ValueError):
    """A message the node cannot use: names the topic and the field."""

    def __init__(self, topic: str, field: str, detail: str):
        super().__init__(f"{topic}: {field}: {detail}")
        self.topic = topic
        self.field = field
        self.detail = detail


# ---------------------------------------------------------------------------------------------
# Images

class ImageData(NamedTuple):
    """A decoded image: `array` uint8 / uint16, HxW (mono) or HxWxC; `bgr` for bgr8 / bgra8."""
    array: np.ndarray
    encoding: str
    bgr: bool

    @property
    def width(self) -> int:
        return int(self.array.shape[1])

    @property
    def height(self) -> int:
        return int(self.array.shape[0])


def _buffer(data: Any) -> np.ndarray:
    """The bytes of a message's uint8[] field (array.array, bytes, a numpy array) as uint8, no copy."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8)
    return np.frombuffer(data, dtype=np.uint8)


def image_from_msg(msg: Any, topic: str) -> ImageData:
    """sensor_msgs/Image -> ImageData (a copy, C-contiguous). Raises MessageError naming the field."""
    enc = str(msg.encoding)
    if enc not in ENCODINGS:
        raise MessageError(topic, "encoding", f"unsupported encoding '{enc}'; supported: {', '.join(ENCODINGS)}")
    ch, dt = ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    for name, v in (("width", w), ("height", h)):
        if v < MIN_SIZE:
            raise MessageError(topic, name, f"{name} {v} is below the model's minimum of {MIN_SIZE} pixels")
    row = w * ch * np.dtype(dt).itemsize
    if step < row:
        raise MessageError(topic, "step", f"step {step} is less than width * bytes per pixel = {row} ({enc})")
    buf = _buffer(msg.data)
    if buf.size != step * h:
        raise MessageError(topic, "data", f"holds {buf.size} bytes, step * height = {step * h}")
    rows = buf.reshape(h, step)[:, :row]
    if dt == np.uint16:
        big = bool(msg.is_bigendian)
        a = np.ascontiguousarray(rows).view(">u2" if big else "<u2").astype(np.uint16)
    else:
        a = np.ascontiguousarray(rows)
    a = a.reshape(h, w) if ch == 1 else a.reshape(h, w, ch)
    return ImageData(a, enc, enc.startswith("bgr"))


def to_rgb8(img: ImageData) -> np.ndarray:
    """uint8 HxWx3 RGB of an ImageData, as the model sees it: 16-bit samples round(v / 257), gray
    replicated, alpha dropped, BGR reordered."""
    a = img.array
    if a.dtype == np.uint16:
        a = ((a.astype(np.uint32) + 128) // 257).astype(np.uint8)  # round(v / 257): no ties for integers
    if a.ndim == 2:
        return np.repeat(a[:, :, None], 3, axis=2)
    a = a[:, :, :3]
    if img.bgr:
        a = a[:, :, ::-1]
    return np.ascontiguousarray(a)


def model_inputs(left: ImageData, right: ImageData) -> Tuple[np.ndarray, np.ndarray, bool]:
    """(left, right, bgr) for Model.run: the arrays as they are when both views share one layout,
    else both as RGB8 (a mono8 left with an rgb8 right, ...)."""
    if left.array.dtype == right.array.dtype and left.array.shape == right.array.shape and left.bgr == right.bgr:
        return left.array, right.array, left.bgr
    return to_rgb8(left), to_rgb8(right), False


def image_fields(array: np.ndarray) -> Dict[str, Any]:
    """The sensor_msgs/Image fields of a float32 HxW array (32FC1, little-endian)."""
    a = np.ascontiguousarray(array, dtype="<f4")
    return {"height": int(a.shape[0]), "width": int(a.shape[1]), "encoding": "32FC1", "is_bigendian": 0,
            "step": int(a.shape[1]) * 4, "data": a.tobytes()}


def float_image_from_fields(msg: Any) -> np.ndarray:
    """float32 HxW of a 32FC1 sensor_msgs/Image (for consumers and tests)."""
    if msg.encoding != "32FC1":
        raise ValueError(f"encoding {msg.encoding}, 32FC1 expected")
    buf = _buffer(msg.data).reshape(int(msg.height), int(msg.step))[:, :int(msg.width) * 4]
    return np.ascontiguousarray(buf).view(">f4" if msg.is_bigendian else "<f4").astype(np.float32)


# ---------------------------------------------------------------------------------------------
# Camera geometry

class Camera(NamedTuple):
    """A rectified camera's projection, adjusted for binning / ROI: P[0,0], P[1,1], P[0,2], P[1,2],
    P[0,3], and the image size it describes."""
    fx: float
    fy: float
    cx: float
    cy: float
    tx: float
    width: int
    height: int


def camera_from_info(info: Any, topic: str) -> Camera:
    """sensor_msgs/CameraInfo -> Camera. Raises MessageError for an uncalibrated or degenerate one."""
    p = [float(v) for v in info.p]
    if len(p) != 12:
        raise MessageError(topic, "p", f"holds {len(p)} numbers, 12 expected (3x4 row-major)")
    if not all(math.isfinite(v) for v in p):
        raise MessageError(topic, "p", "holds a non-finite number")
    if p[0] <= 0 or p[5] <= 0:
        raise MessageError(topic, "p[0]" if p[0] <= 0 else "p[5]", f"P[0,0] = {p[0]:g}, P[1,1] = {p[5]:g}: focal lengths must be > 0 "
                           "(an uncalibrated camera_info has P all zeros)")
    if p[10] != 1.0 or p[8] != 0.0 or p[9] != 0.0:
        raise MessageError(topic, "p[8:12]", f"third row is [{p[8]:g} {p[9]:g} {p[10]:g} {p[11]:g}], [0 0 1 0] expected "
                           "for a rectified camera")
    w, h = int(info.width), int(info.height)
    if w <= 0 or h <= 0:
        raise MessageError(topic, "width" if w <= 0 else "height", f"image size {w}x{h} in the camera_info")
    bx, by = max(int(info.binning_x), 1), max(int(info.binning_y), 1)
    roi = info.roi
    ox, oy = int(roi.x_offset), int(roi.y_offset)
    rw, rh = int(roi.width), int(roi.height)
    if rw == 0 or rh == 0:  # ROS: a zero ROI means the full image
        ox, oy, rw, rh = 0, 0, w, h
    return Camera(fx=p[0] / bx, fy=p[5] / by, cx=(p[2] - ox) / bx, cy=(p[6] - oy) / by, tx=p[3] / bx,
                  width=rw // bx, height=rh // by)


class StereoGeometry(NamedTuple):
    """What the outputs need: f and T of DisparityImage (from the right camera), the left camera's
    fx fy cx cy for the point cloud, and doffs = cx_l - cx_r (subtracted from the network's
    disparity, DisparityImage's convention)."""
    f: float
    t: float
    fx: float
    fy: float
    cx: float
    cy: float
    doffs: float


def stereo_geometry(left: Camera, right: Camera, left_topic: str, right_topic: str,
                    width: int, height: int) -> StereoGeometry:
    """Checks the two cameras against the image size and each other; T = -P_r[0,3] / P_r[0,0]."""
    for cam, topic in ((left, left_topic), (right, right_topic)):
        if (cam.width, cam.height) != (width, height):
            field = "width" if cam.width != width else "height"
            raise MessageError(topic, field, f"the camera_info describes {cam.width}x{cam.height} pixels "
                               f"(after binning / roi), the images are {width}x{height}")
    t = -right.tx / right.fx
    if not t > 0:
        raise MessageError(right_topic, "p[3]", f"P[0,3] = {right.tx:g} gives the baseline T = -P[0,3]/P[0,0] = {t:g}; "
                           "T > 0 expected (P[0,3] = -fx * B for the right camera of a horizontal pair: "
                           "left and right swapped, or the left camera's info?)")
    if abs(left.fx - right.fx) > 1e-3 * right.fx or abs(left.fy - right.fy) > 1e-3 * right.fy:
        raise MessageError(right_topic, "p[0]", f"fx, fy = {right.fx:g}, {right.fy:g} differ from the left camera's "
                           f"{left.fx:g}, {left.fy:g}: the views are not rectified to one camera matrix")
    if abs(left.cy - right.cy) > 0.5:
        raise MessageError(right_topic, "p[6]", f"cy = {right.cy:g} differs from the left camera's {left.cy:g} by more "
                           "than 0.5 px: the rows of the rectified views do not correspond")
    return StereoGeometry(f=right.fx, t=t, fx=left.fx, fy=left.fy, cx=left.cx, cy=left.cy, doffs=left.cx - right.cx)


# ---------------------------------------------------------------------------------------------
# Disparity, point cloud

def disparity_range(maxdisp: int, scale: float, doffs: float) -> Tuple[float, float]:
    """(min_disparity, max_disparity) of DisparityImage: the network regresses over the candidates
    0 .. D-1 at its own scale (D = ceil(maxdisp * scale / 64) * 64 ... maxdisp at scale 1), i.e.
    0 .. (D-1)/scale full-size pixels, minus doffs."""
    d = maxdisp if scale >= 1.0 else int(math.ceil(maxdisp * scale / 64.0)) * 64
    return -doffs, (d - 1) / (scale if scale < 1.0 else 1.0) - doffs


def ros_disparity(disparity: np.ndarray, doffs: float, min_disparity: float) -> np.ndarray:
    """The network's disparity (x_l - x_r; +inf where invalid) as DisparityImage's float32 image:
    d - doffs, and min_disparity - 1 where it is not finite."""
    d = disparity.astype(np.float32) - np.float32(doffs) if doffs else disparity.astype(np.float32, copy=True)
    d[~np.isfinite(d)] = np.float32(min_disparity - 1.0)
    return d


def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """uint8 ...x3 RGB -> uint32 (r << 16) | (g << 8) | b (PointCloud2's packed rgb, read as float32)."""
    c = rgb.astype(np.uint32)
    return (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]


def point_cloud(disp: np.ndarray, rgb: Optional[np.ndarray], geo: StereoGeometry,
                min_disparity: float) -> np.ndarray:
    """Structured CLOUD_DTYPE array, one point per valid pixel in row-major order: Z = f T / d,
    X = (u - cx) Z / fx, Y = (v - cy) Z / fy in the left optical frame (x right, y down, z forward),
    T's unit. disp: DisparityImage's image (already minus doffs). Pixels with d not finite, d <= 0
    or d < min_disparity are dropped. rgb: uint8 HxWx3 of the left view (None: white)."""
    d = disp.astype(np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d > 0) & (d >= min_disparity)
    v, u = np.nonzero(valid)
    dv = d[v, u]
    z = geo.f * geo.t / dv
    out = np.empty(v.size, CLOUD_DTYPE)
    out["x"] = (u - geo.cx) * z / geo.fx
    out["y"] = (v - geo.cy) * z / geo.fy
    out["z"] = z
    out["rgb"] = pack_rgb(rgb[v, u]) if rgb is not None else np.uint32(0xFFFFFF)
    return out


def cloud_fields(points: np.ndarray) -> Dict[str, Any]:
    """The sensor_msgs/PointCloud2 fields (fields as (name, offset, datatype, count) tuples) of
    point_cloud()'s output: unordered (height 1), dense, little-endian."""
    n = int(points.size)
    return {"height": 1, "width": n, "fields": [(name, off, POINTFIELD_FLOAT32, 1) for name, off in CLOUD_FIELDS],
            "is_bigendian": False, "point_step": CLOUD_POINT_STEP, "row_step": CLOUD_POINT_STEP * n,
            "data": points.tobytes(), "is_dense": True}


def cloud_from_fields(msg: Any) -> np.ndarray:
    """Reads a PointCloud2 with this node's layout back into CLOUD_DTYPE (for consumers and tests);
    checks the layout field by field."""
    got = [(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields]
    want = [(name, off, POINTFIELD_FLOAT32, 1) for name, off in CLOUD_FIELDS]
    if got != want or int(msg.point_step) != CLOUD_POINT_STEP or bool(msg.is_bigendian):
        raise ValueError(f"unexpected PointCloud2 layout {got}, point_step {msg.point_step}")
    return np.frombuffer(bytes(_buffer(msg.data)), CLOUD_DTYPE, count=int(msg.width) * int(msg.height))


# ---------------------------------------------------------------------------------------------
# Pairing

LEFT, RIGHT, LEFT_INFO, RIGHT_INFO = 0, 1, 2, 3
STREAMS = (LEFT, RIGHT, LEFT_INFO, RIGHT_INFO)


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class Unpaired(NamedTuple):
    """A message that will never be part of a set: its stream, stamp, reason ("superseded": a newer
    set was complete first; "overflow": the stream's queue was full; "stale": not newer than the
    message its stream gave to the last set; "replaced": a second message with the same stamp came)
    and missing: for a left image the streams that had no partner within slop; for the others
    (LEFT,) when no left image matched it, else ()."""
    stream: int
    stamp: int
    reason: str
    missing: Tuple[int, ...]


class StereoSync:
    """Groups left image, right image, left info and right info into sets by stamp.

    A set is a left image and, in each other stream, the message whose stamp is closest to the left
    image's, within `slop_ns` (0: equal stamps only). A set is emitted as soon as it is complete,
    the newest complete left image first; left images older than an emitted one, and the messages of
    the other streams up to the ones it used, are dropped (reported by add() as Unpaired). Each
    stream keeps at most `queue_size` messages (the oldest goes first). Not thread-safe.
    """

    def __init__(self, slop_ns: int = 0, queue_size: int = 5):
        if slop_ns < 0:
            raise ValueError(f"slop {slop_ns} ns: must be >= 0")
        if queue_size < 1:
            raise ValueError(f"queue_size {queue_size}: must be >= 1")
        self.slop_ns = int(slop_ns)
        self.queue_size = int(queue_size)
        self._q: List[List[Tuple[int, Any]]] = [[] for _ in STREAMS]
        self._last = [-1 for _ in STREAMS]  # stamp of the message each stream gave to the last set

    def pending(self, stream: int) -> int:
        return len(self._q[stream])

    def _match(self, t: int, stream: int) -> Optional[int]:
        best, best_d = None, None
        for i, (ts, _) in enumerate(self._q[stream]):
            d = abs(ts - t)
            if d <= self.slop_ns and (best_d is None or d < best_d):
                best, best_d = i, d
        return best

    def _missing(self, t: int) -> Tuple[int, ...]:
        return tuple(s for s in (RIGHT, LEFT_INFO, RIGHT_INFO) if self._match(t, s) is None)

    def _missing_for(self, stream: int, t: int) -> Tuple[int, ...]:
        """For a left image: the streams without a partner; for another stream's message: (LEFT,)
        when no queued left image is within slop of it (else () : the left image's report covers it)."""
        if stream == LEFT:
            return self._missing(t)
        return () if self._match(t, LEFT) is not None else (LEFT,)

    def add(self, stream: int, stamp: int, item: Any) -> Tuple[Optional[Tuple[int, List[Any]]], List[Unpaired]]:
        """Adds a message; returns (set or None, dropped). A set is (left stamp, [left, right,
        left_info, right_info] items)."""
        dropped: List[Unpaired] = []
        if stamp <= self._last[stream]:
            return None, [Unpaired(stream, stamp, "stale", ())]
        q = self._q[stream]
        for i, (ts, _) in enumerate(q):
            if ts == stamp:  # a second message with one stamp on one stream replaces the first
                dropped.append(Unpaired(stream, ts, "replaced", ()))
                q[i] = (stamp, item)
                break
        else:
            q.append((stamp, item))
            q.sort(key=lambda e: e[0])
        while len(q) > self.queue_size:
            ts, _ = q.pop(0)
            dropped.append(Unpaired(stream, ts, "overflow", self._missing_for(stream, ts)))
        lefts = self._q[LEFT]
        for i in range(len(lefts) - 1, -1, -1):
            t = lefts[i][0]
            idx = [self._match(t, s) for s in (RIGHT, LEFT_INFO, RIGHT_INFO)]
            if any(j is None for j in idx):
                continue
            # what is dropped is reported before the queues change (its missing partners as they are now)
            for ts, _ in lefts[:i]:
                dropped.append(Unpaired(LEFT, ts, "superseded", self._missing(ts)))
            for s, j in zip((RIGHT, LEFT_INFO, RIGHT_INFO), idx):
                dropped.extend(Unpaired(s, ots, "superseded", self._missing_for(s, ots)) for ots, _ in self._q[s][:j])
            items = [lefts[i][1]]
            for s, j in zip((RIGHT, LEFT_INFO, RIGHT_INFO), idx):
                ts, it = self._q[s][j]
                items.append(it)
                self._last[s] = ts
                self._q[s] = self._q[s][j + 1:]
            self._last[LEFT] = t
            self._q[LEFT] = lefts[i + 1:]
            return (t, items), dropped
        return None, dropped


# ---------------------------------------------------------------------------------------------
# The one-slot work queue, statistics, rate-limited logging

class LatestSlot:
    """A queue of one: put() replaces what is waiting (counted in `dropped`), take() blocks until
    an item is there or close() was called (then returns None). Thread-safe."""

    def __init__(self):
        self._cv = threading.Condition()
        self._item: Any = None
        self._has = False
        self._closed = False
        self.dropped = 0

    def put(self, item: Any) -> Optional[Any]:
        """Returns the item it replaced (dropped), or None."""
        with self._cv:
            old = self._item if self._has else None
            if self._has:
                self.dropped += 1
            self._item, self._has = item, True
            self._cv.notify()
            return old

    def take(self, timeout: Optional[float] = None) -> Optional[Any]:
        with self._cv:
            end = None if timeout is None else time.monotonic() + timeout
            while not self._has and not self._closed:
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return None
                self._cv.wait(left)
            if not self._has:
                return None
            item, self._item, self._has = self._item, None, False
            return item

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()


class Stats:
    """Counters of the node and the mean latency (pair complete -> outputs published), overall and
    since the last snapshot(). Thread-safe."""

    def __init__(self):
        self._lock = threading.Lock()
        self.processed = 0
        self.dropped = 0
        self.unpaired = 0
        self.bad = 0
        self.failed = 0
        self.idle = 0
        self._lat_sum = 0.0
        self._lat_n = 0
        self._win_sum = 0.0
        self._win_n = 0
        self._dev_sum = 0.0

    def add(self, name: str, n: int = 1) -> None:
        with self._lock:
            setattr(self, name, getattr(self, name) + n)

    def done(self, latency_s: float, device_ms: float) -> None:
        with self._lock:
            self.processed += 1
            self._lat_sum += latency_s
            self._lat_n += 1
            self._win_sum += latency_s
            self._win_n += 1
            self._dev_sum += device_ms

    def snapshot(self) -> Dict[str, float]:
        """Every counter; mean_latency_ms (overall), recent_latency_ms (since the last snapshot, NaN
        if none), mean_device_ms (Model.run's total_ms)."""
        with self._lock:
            s = {k: getattr(self, k) for k in ("processed", "dropped", "unpaired", "bad", "failed", "idle")}
            s["mean_latency_ms"] = 1e3 * self._lat_sum / self._lat_n if self._lat_n else float("nan")
            s["recent_latency_ms"] = 1e3 * self._win_sum / self._win_n if self._win_n else float("nan")
            s["mean_device_ms"] = self._dev_sum / self._lat_n if self._lat_n else float("nan")
            self._win_sum, self._win_n = 0.0, 0
            return s


class RateLimiter:
    """Per key: the first event passes, later ones at most once per `period` s; allow() returns
    (pass, events suppressed since the last pass)."""

    def __init__(self, period: float, clock: Callable[[], float] = time.monotonic):
        self.period = float(period)
        self.clock = clock
        self._last: Dict[Any, float] = {}
        self._held: Dict[Any, int] = {}

    def allow(self, key: Any) -> Tuple[bool, int]:
        now = self.clock()
        last = self._last.get(key)
        if last is None or now - last >= self.period:
            self._last[key] = now
            return True, self._held.pop(key, 0)
        self._held[key] = self._held.get(key, 0) + 1
        return False, 0


# ---------------------------------------------------------------------------------------------
# Parameters

def resolve_device(value: Any, devices: Sequence[Any]) -> int:
    """The `device` parameter -> a device index: an integer (or a string of digits) is the index of
    dvanet.list_devices(); any other string is a case-insensitive part of a platform name, else of a
    device name, vendor, version or driver string (the first match: "pocl" is in PoCL's version). Raises ValueError naming the devices."""
    names = "; ".join(f"{d.index}: {d.platform} / {d.name}" for d in devices)
    if isinstance(value, bool):
        raise ValueError(f"device {value!r}: an index or a platform name expected; devices: {names}")
    if isinstance(value, int) or (isinstance(value, str) and value.strip().isdigit()):
        i = int(value)
        if not any(d.index == i for d in devices):
            raise ValueError(f"device {i}: no such OpenCL device; devices: {names or 'none'}")
        return i
    if isinstance(value, str) and value.strip():
        v = value.strip().lower()
        for attr in ("platform", "name", "vendor", "version", "driver"):  # "pocl" is in PoCL's version only
            for d in devices:
                if v in str(getattr(d, attr, "")).lower():
                    return int(d.index)
        raise ValueError(f"device '{value}': no OpenCL platform, device name, vendor, version or driver contains it; devices: {names or 'none'}")
    raise ValueError(f"device {value!r}: an index or a platform name expected; devices: {names}")


def as_number(name: str, value: Any, kind: type, lo: Optional[float] = None, hi: Optional[float] = None,
              lo_open: bool = False) -> Any:
    """A parameter as int or float (ROS gives `-p scale:=1` as an integer, `-p maxdisp:=64.0` as a
    double): converts, checks the range, raises ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"parameter {name}: {value!r} is not a number")
    if kind is int:
        if float(value) != int(value):
            raise ValueError(f"parameter {name}: {value!r} is not an integer")
        v: Any = int(value)
    else:
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"parameter {name}: {value!r} is not finite")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ValueError(f"parameter {name}: {v} must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and v > hi:
        raise ValueError(f"parameter {name}: {v} must be <= {hi}")
    return v
