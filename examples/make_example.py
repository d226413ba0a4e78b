#!/usr/bin/env python3
"""Builds examples/motorcycle_pair.png: the official fixture's left and right views side by side.

The left view fills the left half and the right view the right half (256x128 each, 512x128 in
all), the input form `dvanet_cl PAIR` expects. Run from anywhere:

    /usr/bin/python3 examples/make_example.py [FIXTURE_DIR]

FIXTURE_DIR defaults to /work/shared/official_fixture (left.png, right.png).
"""
import os
import sys

import cv2
import numpy as np


def main() -> int:
    src = sys.argv[1] if len(sys.argv) > 1 else "/work/shared/official_fixture"
    left = cv2.imread(os.path.join(src, "left.png"), cv2.IMREAD_COLOR)
    right = cv2.imread(os.path.join(src, "right.png"), cv2.IMREAD_COLOR)
    if left is None or right is None:
        print(f"cannot read left.png/right.png in {src}", file=sys.stderr)
        return 2
    if left.shape != right.shape:
        print(f"left {left.shape} and right {right.shape} differ", file=sys.stderr)
        return 2
    pair = np.concatenate([left, right], axis=1)
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "motorcycle_pair.png")
    if not cv2.imwrite(out, pair, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        print(f"cannot write {out}", file=sys.stderr)
        return 2
    print(f"wrote {out} ({pair.shape[1]}x{pair.shape[0]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
