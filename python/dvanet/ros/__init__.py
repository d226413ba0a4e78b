"""dvanet-ros: a ROS 2 stereo node running DVANet on any OpenCL device.

Usage:
    dvanet-ros [--ros-args -p NAME:=VALUE ... -r FROM:=TO ...]
    python -m dvanet.ros [--ros-args ...]
    dvanet-ros --help

Needs the ROS 2 Python packages: pip install 'dvanet[ros]' (PyPI wheels of rclpy, Fast DDS and the
message packages; no ROS installation). The topic names are those of stereo_image_proc, relative
to the node's namespace (-r __ns:=/stereo), each remappable with -r.

Subscribes (rectified views, as stereo_image_proc's disparity node):
    left/image_rect, right/image_rect     sensor_msgs/Image: mono8, mono16, rgb8, bgr8, rgba8, bgra8
                                          (8UC1 / 16UC1 read as mono8 / mono16)
    left/camera_info, right/camera_info   sensor_msgs/CameraInfo of the rectified cameras (P used)
  The four are grouped by stamp: equal stamps (slop 0) or within `slop` seconds of the left
  image's stamp.
Publishes (each only while someone subscribes to it; nothing is computed while nobody does):
    disparity    stereo_msgs/DisparityImage: 32FC1 disparity of the left view, d = x_l - x_r -
                 (cx_l - cx_r); f, t (Z = f t / d) from the right camera_info's P (t = -P[0,3]/P[0,0]);
                 invalid pixels (min_confidence, lr_check) hold min_disparity - 1
    points2      sensor_msgs/PointCloud2: x y z (float32, metres if P is in metres) in the left
                 optical frame + packed rgb (float32) of the left view; invalid pixels dropped
    confidence   sensor_msgs/Image 32FC1 in [0, 1]: the network's confidence
    /diagnostics diagnostic_msgs/DiagnosticArray, 1 Hz: frames processed / dropped / unpaired, bad
                 messages, mean latency, the OpenCL device
  Every output carries the left image's header.
Parameters (read at start; a change at run time is refused):
    device          0       OpenCL device: an index of `dvanet_cl --list-devices`, or part of a
                            platform or device name ("pocl", "NVIDIA", ...)
    weights         ""      .safetensors or original .ckpt; "" = the bundled model
    maxdisp         0       disparity range, a multiple of 64; 0 = the model's own
    precision       fp32    fp32 | fp16 (half storage of the 3D part)
    scale           1.0     run the network at this fraction of the size (0 < scale <= 1)
    min_confidence  0.0     pixels of lower confidence are invalid
    lr_check        0.0     left-right check tolerance in px (0 = off; about twice the time)
    queue_size      5       messages kept per input while pairing; depth of the topics' QoS
    slop            0.0     seconds: 0 = exact stamps, else approximate pairing within slop
    reliability     reliable  input QoS: reliable | best_effort. A reliable subscription gets
                            nothing from a best_effort (sensor-data QoS) publisher, and says so
                            in the log (incompatible QoS): set best_effort for such a driver.
                            best_effort loses large images on Fast DDS's default UDP buffers
                            (measured here: 640x480 rgb8 pairs after the first never arrived)
Behaviour: one Model for the node's life. A worker thread runs the network on the newest complete
pair; a pair that arrives while it works waits in a single slot, and a newer one replaces it (the
older is dropped, counted, logged at most every 5 s). A bad message (unsupported encoding, wrong
step or data size, size mismatch between the views or with the camera_info, uncalibrated or
degenerate camera_info, a missing partner) is one logged error naming the topic and the field; the
node goes on. SIGINT / SIGTERM: the current pair finishes, the node exits with status 0.
Exit status 2: a bad parameter or argument; 3: the model or device could not be set up.

The ROS-free logic (conversions, pairing, point-cloud packing) is dvanet.ros.core.
"""
from __future__ import annotations

import sys
from typing import List, Optional


def main(argv: Optional[List[str]] = None) -> int:
    """The console script `dvanet-ros`: --help, or the node (rclpy is imported here, not at package
    import). argv: sys.argv's form (program name first); returns the exit status."""
    args = list(sys.argv if argv is None else argv)
    own = args[1:args.index("--ros-args")] if "--ros-args" in args else args[1:]
    if any(a in ("-h", "--help") for a in own):
        print(__doc__)
        return 0
    if own:
        print(f"dvanet-ros: unknown argument {own[0]!r} (parameters go after --ros-args, e.g. "
              "--ros-args -p device:=0; see --help)", file=sys.stderr)
        return 2
    try:
        from .node import main as _main
    except ImportError as e:
        print(f"dvanet-ros: the ROS 2 Python packages are not installed ({e}); pip install 'dvanet[ros]'",
              file=sys.stderr)
        return 2
    return _main(args)


__all__ = ["main"]
