"""DVANet stereo matching on any OpenCL device, from NumPy.

    import dvanet
    m = dvanet.Model()                      # the bundled model on device 0
    r = m.run(left, right)                  # uint8/uint16 HxW, HxWx1, HxWx3 (RGB) or HxWx4 arrays
    r.disparity, r.depth_norm               # float32 HxW numpy arrays
    m.run(cv2.imread(a), cv2.imread(b), bgr=True)

Errors: dvanet.Error > InputError (also ValueError) > WeightsError; DeviceError (also
RuntimeError) > ClError, BuildError, DeviceLimitError; DeviceIndexError (both an InputError and a
DeviceError); OutputError (also OSError); BusyError (also RuntimeError).

Threads: Model.run releases the GIL while the device works, so Models in different threads run
concurrently. A Model is not thread-safe: calling run() on one Model from a second thread while the
first is inside raises BusyError (nothing is queued). Use one Model per thread.
"""
from __future__ import annotations

import json as _json
import os as _os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as _np

from ._errors import (BuildError, BusyError, ClError, DeviceError, DeviceIndexError, DeviceLimitError, Error,
                      InputError, OutputError, WeightsError)
from . import _dvanet

__version__: str = _dvanet.version()

__all__ = [
    "__version__", "list_devices", "list_device_profiles", "plan", "self_test", "DeviceInfo", "Model", "Result", "bundled_model", "read_pfm", "write_pfm",
    "write_png16", "read_image", "metrics", "wrde", "Error", "InputError", "WeightsError", "DeviceError",
    "ClError", "BuildError", "DeviceLimitError", "DeviceIndexError", "OutputError", "BusyError",
]

DeviceInfo = _dvanet.DeviceInfo

BUNDLED_MODEL_NAME = "dvanet_synth.safetensors"


def self_test(device: int = 0, weights: Optional[Union[str, _os.PathLike]] = None,
              fixture: Optional[str] = None) -> Dict[str, Any]:
    """Does this device compute DVANet correctly? Runs the bundled model on its small fixture
    (dvanet/models/dvanet_synth.selftest.bin, a float64 answer) through every kernel path, as
    `dvanet_cl --self-test` does. Returns a dict: device, weights, fixture, width, height, maxdisp,
    default_pass (the verdict: the default path is within its limits) and paths (one dict per path:
    name, is_default, ran, pass, mean_abs, max_abs, mean_bar, max_bar, seconds, note).
    weights: another .safetensors with its own NAME.selftest.bin next to it (or fixture=FILE).
    """
    w = bundled_model() if weights is None else _os.fspath(weights)
    return _dvanet.self_test(int(device), w, fixture or "")


def bundled_model() -> str:
    """Path of the bundled model inside the installed package (dvanet/models/)."""
    p = _os.path.join(_os.path.dirname(_os.path.abspath(__file__)), "models", BUNDLED_MODEL_NAME)
    if not _os.path.isfile(p):
        raise WeightsError(f"the bundled model {BUNDLED_MODEL_NAME} was not found (looked in {p}); "
                           "pass weights=FILE (.ckpt or .safetensors)")
    return p


def list_devices() -> List[DeviceInfo]:
    """Every OpenCL device of every platform: index (the `device` of Model), platform, name, vendor,
    type ("CPU", "GPU", ...), version, driver, global_mem and max_alloc (bytes), compute_units.
    Raises DeviceError when no OpenCL platform is installed."""
    return _dvanet.list_devices()


class Result:
    """The outputs of one Model.run.

    disparity: float32 HxW, disparity of the left view in pixels.
    depth_norm: float32 HxW, the depth branch's normalized depth map.
    stage_ms: dict of stage name -> milliseconds; total_ms; layer_ms (with Model(profiling=True)).
    channel_attention: float32 32 x Hp/4 x Wp/4 (with run(..., channel_attention=True)), else None.
    probability: float32 maxdisp x H x W (with run(..., probability=True)), else None.
    confidence: float32 HxW in [0, 1], the softmax mass within +-2 px of the disparity (with
      run(..., confidence=True) or min_confidence), else None.
    valid: float32 HxW, 1 = valid, 0 = invalid (with min_confidence or lr_check), else None; invalid
      pixels hold +inf in disparity.
    disparity_right: float32 HxW, the right view's disparity (with lr_check), else None.
    started, finished: time.monotonic() seconds at which the device work began and ended.
    """

    __slots__ = ("disparity", "depth_norm", "stage_ms", "layer_ms", "total_ms", "channel_attention", "probability",
                 "confidence", "valid", "disparity_right", "started", "finished", "width", "height")

    def __init__(self, d: Dict[str, Any]):
        self.disparity = d["disparity"]
        self.depth_norm = d["depth_norm"]
        self.stage_ms = dict(d["stage_ms"])
        self.layer_ms = dict(d["layer_ms"])
        self.total_ms = float(d["total_ms"])
        self.channel_attention = d.get("channel_attention")
        self.probability = d.get("probability")
        self.confidence = d.get("confidence")
        self.valid = d.get("valid")
        self.disparity_right = d.get("disparity_right")
        self.started = float(d["started"])
        self.finished = float(d["finished"])
        self.width = int(d["width"])
        self.height = int(d["height"])

    def __repr__(self) -> str:
        return f"Result({self.width}x{self.height}, total_ms={self.total_ms:.1f})"


def _memory_size(v: Optional[Union[int, str]]) -> str:
    """max_memory as the string the library parses: None -> "" (no budget), an int -> its bytes."""
    if v is None:
        return ""
    if isinstance(v, bool) or not isinstance(v, (int, str)):
        raise InputError(f"max_memory {v!r}: expected bytes (int) or a size string such as '512M' or '1.5G'")
    if isinstance(v, int) and v <= 0:
        raise InputError(f"max_memory {v}: the size must be at least 1 byte")
    if isinstance(v, str) and not v.strip():
        raise InputError("max_memory '': expected bytes or a size such as '512M' (None: no budget)")
    return str(v)


def _image_array(a: Any, which: str) -> _np.ndarray:
    a = _np.asarray(a)
    if a.dtype not in (_np.uint8, _np.uint16):
        raise InputError(f"{which} image: unsupported dtype {a.dtype}; uint8 or uint16 arrays are accepted")
    return a


def list_device_profiles() -> List[Tuple[str, str]]:
    """The built-in device profiles plan() knows: (name, description) pairs, as
    `dvanet_cl --list-profiles` prints them."""
    return [tuple(p) for p in _dvanet.list_device_profiles()]


def plan(width: int, height: int, weights: Optional[Union[str, _os.PathLike]] = None, device: int = 0,
         maxdisp: Optional[int] = None, *, profile: Optional[str] = None, scale: float = 1.0,
         precision: str = "fp32", max_memory: Optional[Union[int, str]] = None, confidence: bool = False,
         lr_check: float = 0.0, dump_programs: Optional[Union[str, _os.PathLike]] = None) -> Dict[str, Any]:
    """Every kernel launch Model(...).run() would make on a width x height pair, decided by the same
    code, with nothing built, allocated or run (README, "Plan"; `dvanet_cl --plan`).

    profile: a name of list_device_profiles(): plan for that device (no OpenCL device needed);
    None = the device `device`. dump_programs: a folder that receives each distinct program as its
    driver would get it, and plan.json. The other arguments are those of Model and Model.run.
    Returns a dict: device, platform, profile, device_class ("gpu", "intel-gpu", "cpu" or "intel-cpu": the record
    of defaults it planned with), width, height, maxdisp, device_bytes (planned peak),
    tiles (tiles_x, tiles_y, tile_width, tile_height), launches (a list of dicts: layer, program,
    kernel, options, where, global, local; in launch order) and layer_cost (per layer: kind, flops,
    gemm_flops, bytes_read, bytes_written).
    """
    w = bundled_model() if weights is None else _os.fspath(weights)
    opts = {}
    if confidence:
        opts["confidence"] = True
    if lr_check:
        opts["lr_check"] = float(lr_check)
    return _dvanet.plan(w, int(device), 0 if maxdisp is None else int(maxdisp), float(scale), str(precision),
                        _memory_size(max_memory), int(width), int(height), opts, profile or "",
                        _os.fspath(dump_programs) if dump_programs else "")


class Model:
    """A DVANet model on one OpenCL device.

    weights: a .safetensors or original .ckpt file; None = the bundled model (shipped in the package).
    device: index from list_devices().
    maxdisp: disparity range, a multiple of 64; None = the model's own (its metadata, else 192).
    cache_dir / tuning_file: as ModelOptions (None = default, "off" = none); the DVANET_* environment
    variables override them (README, "Settings"). profiling: per-layer times in Result.layer_ms.
    scale: run the network at this fraction of the input size (0 < scale <= 1; maxdisp stays in
    full-size pixels) and return the disparity at the input size (README, "Confidence, left-right
    check and scale").
    precision: "fp32" (default) or "fp16": half storage of the cost volumes and 3D weights, about
    half the device memory, float arithmetic (README, "Precision"); DVANET_PRECISION overrides it.
    max_memory: device memory budget, bytes (int) or a size string ("512M", "1.5G"; powers of 1024);
    None = the device's own limits. A pair whose planned memory exceeds it runs as overlapping tiles,
    blended, each planned within it (README, "Tiles"; tile_plan() says how); DeviceLimitError only
    when even the smallest tile does not fit.
    """

    def __init__(self, weights: Optional[Union[str, _os.PathLike]] = None, device: int = 0,
                 maxdisp: Optional[int] = None, *, cache_dir: Optional[str] = None,
                 tuning_file: Optional[str] = None, profiling: bool = False, scale: float = 1.0,
                 precision: str = "fp32", max_memory: Optional[Union[int, str]] = None):
        w = bundled_model() if weights is None else _os.fspath(weights)
        self.weights = w
        self._m = _dvanet.Model(w, int(device), 0 if maxdisp is None else int(maxdisp), cache_dir or "",
                                tuning_file or "", bool(profiling), float(scale), str(precision),
                                _memory_size(max_memory))

    def run(self, left: Any, right: Any, bgr: bool = False, *, channel_attention: bool = False,
            probability: bool = False, confidence: bool = False, min_confidence: float = 0.0,
            lr_check: float = 0.0) -> Result:
        """Runs the network on one pair of the same size (at least 32x32).

        left, right: uint8 or uint16 arrays HxW (gray), HxWx1, HxWx3 (RGB; BGR with bgr=True, as
        cv2.imread returns them) or HxWx4 (RGBA / BGRA, the alpha is ignored). 16-bit samples become
        round(v / 257) as dvanet_cl does with 16-bit files. The GIL is released while it runs.
        confidence: fill Result.confidence. min_confidence C: pixels of confidence below C invalid.
        lr_check PX: left-right check (about twice the time): left pixels whose match in the right
        view disagrees by more than PX, or falls outside it, invalid (+inf in disparity).
        """
        # New RunOptions fields: add the keyword here, pass it on in `opts`, and add a line to
        # run_fields() in python/src/model.cpp (and the keyword to _dvanet.pyi / __init__.pyi).
        opts = {}
        if channel_attention:
            opts["channel_attention"] = True
        if probability:
            opts["probability"] = True
        if confidence:
            opts["confidence"] = True
        if min_confidence:
            opts["min_confidence"] = float(min_confidence)
        if lr_check:
            opts["lr_check"] = float(lr_check)
        l, r = _image_array(left, "left"), _image_array(right, "right")
        return Result(self._m.run(l, r, bool(bgr), opts))

    @property
    def maxdisp(self) -> int:
        """The disparity range in use."""
        return self._m.maxdisp

    @property
    def scale(self) -> float:
        """The network's scale (Model(scale=...))."""
        return self._m.scale

    @property
    def metadata(self) -> Dict[str, str]:
        """The weights file's metadata (safetensors __metadata__; empty for a .ckpt)."""
        return dict(self._m.metadata)

    @property
    def device(self) -> DeviceInfo:
        return self._m.device

    @property
    def peak_device_bytes(self) -> int:
        return self._m.peak_device_bytes

    def memory_needed(self, width: int, height: int) -> int:
        """Device bytes a pair of this size needs."""
        return self._m.memory_needed(int(width), int(height))

    def tile_plan(self, width: int, height: int, probability: bool = False) -> Dict[str, Any]:
        """How run() runs a pair of this size under max_memory: tiles_x, tiles_y, tile_width,
        tile_height, net_width, net_height, context, budget, tile_bytes, untiled_bytes, tiled.
        Raises DeviceLimitError when even the smallest tile does not fit the budget."""
        return self._m.tile_plan(int(width), int(height), bool(probability))

    def __repr__(self) -> str:
        return f"Model({self.weights!r}, device={self.device.index}, maxdisp={self.maxdisp})"


def _float2d(a: Any, what: str) -> _np.ndarray:
    a = _np.asarray(a)
    if a.dtype.kind not in "fiu":
        raise InputError(f"{what}: unsupported dtype {a.dtype}; a real-valued HxW array expected")
    return a.astype(_np.float32, copy=False)


def read_pfm(path: Union[str, _os.PathLike]) -> _np.ndarray:
    """Reads a PFM file: float32 HxW ("Pf") or HxWx3 ("PF"), rows top to bottom."""
    return _dvanet.read_pfm(_os.fspath(path))


def write_pfm(path: Union[str, _os.PathLike], array: Any) -> None:
    """Writes a 2-D array as a little-endian "Pf" PFM (float32, written atomically), as dvanet_cl's
    STEM_disp.pfm."""
    _dvanet.write_pfm(_os.fspath(path), _float2d(array, _os.fspath(path)))


def write_png16(path: Union[str, _os.PathLike], disparity: Any) -> None:
    """Writes a disparity as dvanet_cl's STEM_disp.png: 16-bit PNG of round(256 d) clamped to
    [1, 65535], 0 where d is not finite (KITTI convention); atomically."""
    _dvanet.write_png16(_os.fspath(path), _float2d(disparity, _os.fspath(path)))


def read_image(path: Union[str, _os.PathLike]) -> _np.ndarray:
    """Reads an image file as dvanet_cl does (8/16-bit, gray/RGB/RGBA): uint8 HxWx3 RGB."""
    return _dvanet.read_image(_os.fspath(path))


def _mask(v: Any) -> Optional[_np.ndarray]:
    if v is None:
        return None
    v = _np.asarray(v)
    return v if v.dtype in (_np.bool_, _np.uint8) else (v != 0)


def metrics(est: Any, gt: Any, valid: Any = None, max_disp: float = 192) -> Dict[str, float]:
    """Disparity metrics of one image, as dvanet_eval: epe (px), bad1..bad4 (fractions of pixels
    with |est - gt| > 1..4 px), d1 (KITTI: > 3 px and > 5 %), valid_pixels. The pixels counted are
    those with a finite gt in (0.1, max_disp) (max_disp <= 0: no upper bound) where `valid` (bool or
    uint8 HxW, optional) is nonzero. NaN figures when no pixel is counted."""
    return _dvanet.metrics(_float2d(est, "est"), _float2d(gt, "gt"), _mask(valid), float(max_disp))


def wrde(est: Any, gt: Any, focal: float, baseline: float, doffs: float = 0.0, *, zmin: float, zmax: float,
         res: float, min_images: int = 10, min_pixels: int = 10, valid: Any = None, max_disp: float = 192,
         unit: str = "m", label: str = "est") -> Dict[str, Any]:
    """The paper's WRDE and every disparity figure, as the dict `dvanet_eval --est E --gt G --focal F
    --baseline B --zmin .. --zmax .. --res .. --json FILE` writes (non-finite numbers are None).

    est, gt: one HxW disparity each, or equal-length lists of them (a dataset: figures per image,
    averaged as dvanet_eval does). Depth z = focal * baseline / (d + doffs). min_images: a depth bin
    is kept with at least this many images (10, the paper's rule, as dvanet_eval; use 1 for one pair).
    """
    many = isinstance(est, (list, tuple))
    ests = [_float2d(e, "est") for e in (est if many else [est])]
    gts = [_float2d(g, "gt") for g in (gt if isinstance(gt, (list, tuple)) else [gt])]
    if valid is None:
        masks: List[Optional[_np.ndarray]] = []
    else:
        masks = [_mask(v) for v in (valid if isinstance(valid, (list, tuple)) else [valid])]
    s = _dvanet.wrde_json(ests, gts, masks, float(focal), float(baseline), float(doffs), float(zmin), float(zmax),
                          float(res), int(min_images), int(min_pixels), float(max_disp), str(unit), str(label))
    return _json.loads(s)
