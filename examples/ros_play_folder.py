#!/usr/bin/env python3
"""Plays a folder of rectified stereo pairs as ROS 2 topics, as a camera driver would: for each pair
left/image_rect, right/image_rect (rgb8, or --encoding) and left/camera_info, right/camera_info with
one stamp (now). A plain rclpy publisher: it needs only the [ros] extra's packages and dvanet (to
read the images), not the node.

    python examples/ros_play_folder.py --left-dir L/ --right-dir R/ --focal 700 --baseline 0.12
    python examples/ros_play_folder.py --left-dir L/ --right-dir R/ --calib calib.txt --rate 0 --report

Pairs are matched by file name (as dvanet_cl --left-dir/--right-dir). Geometry: --focal F (px)
--baseline B (m) [--cx --cy, default the image centre] [--doffs X: cx_left - cx_right], or
--calib FILE, a Middlebury calib.txt (cam0, cam1, baseline in mm, which becomes metres).
--rate HZ (default 1; 0 = the next pair when the node has answered the previous one, with
--report); --loop repeats the folder; --report subscribes to `disparity` and prints each pair's
latency (publish -> DisparityImage received) and a summary. Topic names are remappable with
--ros-args -r, like any ROS node's (e.g. -r __ns:=/stereo).
"""
import argparse
import os
import re
import sys
import threading
import time

import numpy as np


def middlebury_calib(path):
    """(fx, fy, cx_left, cy, cx_right, baseline in metres) of a Middlebury calib.txt."""
    kv = {}
    with open(path) as f:
        for line in f:
            if "=" in line:
                k, v = line.split("=", 1)
                kv[k.strip()] = v.strip()
    try:
        def cam(k):
            nums = [float(x) for x in re.split(r"[\s;\[\]]+", kv[k]) if x]
            if len(nums) != 9:
                raise ValueError(f"{k}: 9 numbers expected")
            return nums
        c0, c1 = cam("cam0"), cam("cam1")
        return c0[0], c0[4], c0[2], c0[5], c1[2], float(kv["baseline"]) / 1000.0
    except (KeyError, ValueError) as e:
        raise SystemExit(f"{path}: not a Middlebury calib.txt ({e})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--left-dir", required=True)
    ap.add_argument("--right-dir", required=True)
    ap.add_argument("--focal", type=float)
    ap.add_argument("--baseline", type=float, help="metres")
    ap.add_argument("--cx", type=float)
    ap.add_argument("--cy", type=float)
    ap.add_argument("--doffs", type=float, default=0.0, help="cx_left - cx_right, px")
    ap.add_argument("--calib", help="Middlebury calib.txt")
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--encoding", default="rgb8", choices=["rgb8", "bgr8", "mono8"])
    ap.add_argument("--frame-id", default="stereo_left_optical_frame")
    ap.add_argument("--timeout", type=float, default=120.0, help="s to wait for the node (subscribers, answers)")
    import rclpy
    from rclpy.utilities import remove_ros_args
    args = ap.parse_args(remove_ros_args(sys.argv)[1:])
    if args.calib is None and (args.focal is None or args.baseline is None):
        ap.error("--focal and --baseline (or --calib) are required")
    if args.rate == 0 and not args.report:
        ap.error("--rate 0 needs --report (the next pair goes when the previous one is answered)")

    from sensor_msgs.msg import CameraInfo, Image
    from stereo_msgs.msg import DisparityImage

    names = sorted(set(os.listdir(args.left_dir)) & set(os.listdir(args.right_dir)))
    if not names:
        raise SystemExit(f"no file name is in both {args.left_dir} and {args.right_dir}")

    rclpy.init(args=sys.argv)
    node = rclpy.create_node("dvanet_play_folder")
    pubs = {k: node.create_publisher(t, n, 10) for k, t, n in (
        ("l", Image, "left/image_rect"), ("r", Image, "right/image_rect"),
        ("li", CameraInfo, "left/camera_info"), ("ri", CameraInfo, "right/camera_info"))}
    answered = {}
    cv = threading.Condition()

    def on_disp(m):
        with cv:
            answered[(m.header.stamp.sec, m.header.stamp.nanosec)] = time.monotonic()
            cv.notify_all()
    if args.report:
        node.create_subscription(DisparityImage, "disparity", on_disp, 10)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    try:
        lat = play(args, names, node, pubs, answered, cv)
    except KeyboardInterrupt:
        lat = []
    finally:
        ex.shutdown(timeout_sec=2)
        spin.join(2)
        node.destroy_node()
        rclpy.try_shutdown()
    if args.report and lat:
        print(f"{len(lat)} pairs answered: latency mean {1e3 * np.mean(lat):.0f} ms, min {1e3 * min(lat):.0f}, "
              f"max {1e3 * max(lat):.0f}")


def play(args, names, node, pubs, answered, cv):
    """Publishes the pairs; returns the latencies (s) of the answered ones (with --report)."""
    import rclpy
    import dvanet
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import CameraInfo, Image

    end = time.monotonic() + args.timeout
    while any(p.get_subscription_count() == 0 for p in pubs.values()):
        if not rclpy.ok():
            return []
        if time.monotonic() > end:
            raise SystemExit(f"no subscriber on {[p.topic_name for p in pubs.values()]} after {args.timeout:g} s: "
                             "is dvanet-ros running (same ROS_DOMAIN_ID)?")
        time.sleep(0.1)

    def image(stamp, a):
        m = Image()
        m.header.stamp, m.header.frame_id = stamp, args.frame_id
        if args.encoding == "mono8":
            a = a[:, :, 1]
        elif args.encoding == "bgr8":
            a = a[:, :, ::-1]
        a = np.ascontiguousarray(a)
        m.height, m.width, m.encoding, m.is_bigendian = a.shape[0], a.shape[1], args.encoding, 0
        m.step = a.strides[0]
        m.data = a.tobytes()
        return m

    def info(stamp, w, h, right):
        if args.calib:
            fx, fy, cxl, cy, cxr, b = middlebury_calib(args.calib)
        else:
            fx = fy = args.focal
            b = args.baseline
            cxl = (w - 1) / 2.0 if args.cx is None else args.cx
            cy = (h - 1) / 2.0 if args.cy is None else args.cy
            cxr = cxl - args.doffs
        cx = cxr if right else cxl
        m = CameraInfo()
        m.header.stamp, m.header.frame_id = stamp, args.frame_id
        m.width, m.height, m.distortion_model = w, h, "plumb_bob"
        m.d = [0.0] * 5
        m.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
        m.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        m.p = [fx, 0.0, cx, -fx * b if right else 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        return m

    lat = []
    while rclpy.ok():
        for name in names:
            left = dvanet.read_image(os.path.join(args.left_dir, name))
            right = dvanet.read_image(os.path.join(args.right_dir, name))
            h, w = left.shape[:2]
            ns = time.time_ns()
            stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            t0 = time.monotonic()
            pubs["l"].publish(image(stamp, left))
            pubs["r"].publish(image(stamp, right))
            pubs["li"].publish(info(stamp, w, h, False))
            pubs["ri"].publish(info(stamp, w, h, True))
            if args.report:
                key = (stamp.sec, stamp.nanosec)
                wait = args.timeout if args.rate == 0 else 1.0 / args.rate
                deadline = time.monotonic() + wait
                with cv:
                    while key not in answered and rclpy.ok() and time.monotonic() < deadline:
                        cv.wait(min(0.2, max(0.0, deadline - time.monotonic())))
                    ok = key in answered
                if ok:
                    lat.append(answered[key] - t0)
                    print(f"{name}: {w}x{h}, disparity after {1e3 * lat[-1]:.0f} ms", flush=True)
                else:
                    print(f"{name}: {w}x{h}, no disparity (dropped, or the node is slower than --rate)", flush=True)
            if args.rate > 0:
                time.sleep(max(0.0, 1.0 / args.rate - (time.monotonic() - t0)))
            if not rclpy.ok():
                break
        if not args.loop:
            break
    return lat


if __name__ == "__main__":
    main()
