#!/usr/bin/python3
"""Synthetic rectified stereo pairs with exact ground truth (layered slanted planes).

Scene model
-----------
A scene is a stack of layers, each a planar surface in *disparity space* of the LEFT view,

    d_k(x, y) = a_k + b_k * x + c_k * y          (x, y: left-image pixel coordinates)

with a support mask M_k(x, y) given analytically (continuous coordinates: polygon, ellipse, smooth
blob, thin bar; the background layer covers everything) and a texture T_k painted in left-image
coordinates.  Along any viewing ray the visible surface is the one with the LARGEST disparity
(smallest depth), in both views, because a 3D point has the same disparity seen from either
camera.

Left view: pixel (x, y) shows layer k* = argmax_{k : M_k(x,y)} d_k(x, y) and its colour is
T_k*(x, y) (an integer sample of the texture, no interpolation).

Right view (x_r = x_l - d): for right pixel (x_r, y) and a planar layer, the left coordinate that
lands on it solves x_l = x_r + d_k(x_l, y), i.e.

    d_k^R(x_r, y) = (a_k + b_k * x_r + c_k * y) / (1 - b_k),      x_l = x_r + d_k^R

(exact for planes, |b_k| < 1).  The layer covers the right pixel when M_k(x_l, y) holds; the front
layer is the one with the largest d_k^R; the colour is T_k(x_l, y) with linear interpolation
along x (rows are rectified, y is an integer).  This is an exact forward warp with z-buffer, done
analytically per layer: no holes, no splatting.

Ground truth
------------
* ``disp``: left-view disparity, float32, exact (the plane value at the pixel centre).
* ``noc``: non-occluded mask of the left view: the left pixel's surface point, projected to
  x_r = x - d, is the front-most surface of the right view there AND lies inside the right image
  (x_r >= 0).  Pixels that leave the right frame count as occluded.
* ``depth``: normalized depth target Z = d_min / max(d, d_min) with d_min = 1.0 (the paper's
  Scene Flow value), so Z lies in (0, 1]; disparities below 1 px are clipped to 1 px for this
  target only (the disparity GT is not clipped).
* ``layer_left`` / ``layer_right``: index of the visible layer in each view (0 = background).

Textures: procedural multi-scale noise, crops of photographs shipped by Debian's python3-skimage
(never the Motorcycle images: they are the evaluation pair), repetitive patterns, and deliberately
texture-less content (flat colour, smooth gradient, low contrast, over-exposed / clipped).
Photometric effects (off with ``photometric=False``): per-view gain/offset/colour differences,
a shared slight blur, independent Gaussian noise, clipping and 8-bit quantization.

Usage:  from synth import SceneGenerator;  g = SceneGenerator(maxdisp=64)
        s = g.sample(rng, H, W)     # dict of numpy arrays
        /usr/bin/python3 tools/synth/synth.py --out /tmp/synth_preview --n 8   (PNG previews)
"""
from __future__ import annotations

import argparse
import os
from typing import Dict, List, Optional

import numpy as np

try:
    import cv2
except ImportError:  # pragma: no cover
    cv2 = None

D_MIN = 1.0  # normalized depth target: Z = D_MIN / max(d, D_MIN)

SKIMAGE_DATA = "/usr/lib/python3/dist-packages/skimage/data"
# Photographs / natural images usable as textures. The Motorcycle pair is held out (evaluation).
PHOTO_FILES = ["astronaut.png", "coffee.png", "chelsea.png", "rocket.jpg", "brick.png",
               "grass.png", "gravel.png", "camera.png", "coins.png", "moon.png", "ihc.png",
               "hubble_deep_field.jpg", "retina.jpg", "color.png", "cell.png", "page.png",
               "text.png", "horse.png", "logo.png"]
EXCLUDED = ("motorcycle",)


# ------------------------------------------------------------------------------------------------
# Texture sources
# ------------------------------------------------------------------------------------------------

def _resize(img: np.ndarray, w: int, h: int) -> np.ndarray:
    if cv2 is not None:
        interp = cv2.INTER_AREA if (w < img.shape[1] and h < img.shape[0]) else cv2.INTER_CUBIC
        return cv2.resize(img, (w, h), interpolation=interp)
    from PIL import Image  # fallback, slower
    chans = [np.asarray(Image.fromarray(img[..., c]).resize((w, h), Image.BICUBIC))
             for c in range(img.shape[2])]
    return np.stack(chans, -1).astype(np.float32)


def photo_dir() -> str:
    """Where the photographs are read from: $DVANET_SYNTH_PHOTOS, else Debian's python3-skimage."""
    return os.environ.get("DVANET_SYNTH_PHOTOS") or SKIMAGE_DATA


def load_photos(data_dir: Optional[str] = None) -> List[np.ndarray]:
    """float32 RGB images in [0, 255] (grayscale replicated to 3 channels), every file of
    PHOTO_FILES from `data_dir` (default photo_dir()). A missing folder or file is an error, never
    a silent change of the generated scenes: the same seed must render the same data on every
    machine. Procedural textures only is an explicit choice: pass photos=[] to the generator."""
    from PIL import Image
    data_dir = photo_dir() if data_dir is None else data_dir
    names = [n for n in PHOTO_FILES if not any(e in n for e in EXCLUDED)]
    if not os.path.isdir(data_dir):
        raise FileNotFoundError(
            f"synth: photograph folder {data_dir} not found (Debian's python3-skimage installs it: "
            f"apt-get install python3-skimage; or set DVANET_SYNTH_PHOTOS, or pass photos=[] for "
            f"procedural textures only)")
    missing = [n for n in names if not os.path.isfile(os.path.join(data_dir, n))]
    if missing:
        raise FileNotFoundError(f"synth: {len(missing)} of {len(names)} photographs missing in "
                                f"{data_dir}: {', '.join(missing)}")
    out = []
    for name in names:
        im = Image.open(os.path.join(data_dir, name))
        if im.mode == "RGBA":
            bg = Image.new("RGB", im.size, (128, 128, 128))
            bg.paste(im, mask=im.split()[3])
            im = bg
        im = np.asarray(im.convert("RGB"), dtype=np.float32)
        out.append(np.ascontiguousarray(im))
    return out


class TextureBank:
    """Generates (H, Wt, 3) float32 textures in [0, 255] (may exceed before clipping)."""

    def __init__(self, photos: Optional[List[np.ndarray]] = None):
        """photos None: every photograph of load_photos() (an error when one is missing);
        a list (possibly empty): exactly those images. `source` says which, for logs."""
        if photos is None:
            self.photos = load_photos()
            self.source = f"{len(self.photos)} photographs from {photo_dir()}"
        else:
            self.photos = list(photos)
            self.source = (f"{len(self.photos)} photographs given by the caller" if self.photos
                           else "no photographs (procedural textures only, chosen by the caller)")

    # -- procedural ------------------------------------------------------------------------------
    @staticmethod
    def noise(rng, H, W, scales=None, beta=None, colour=True):
        if scales is None:
            n = rng.integers(2, 6)
            scales = sorted(rng.choice([1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48], n, replace=False))
        if beta is None:
            beta = rng.uniform(0.0, 1.2)
        acc = np.zeros((H, W, 3), np.float32)
        for s in scales:
            gh, gw = H // s + 3, W // s + 3
            g = rng.standard_normal((gh, gw, 3 if colour else 1)).astype(np.float32)
            if g.shape[2] == 1:
                g = np.repeat(g, 3, 2)
            up = _resize(g, gw * s, gh * s)[:H, :W] if s > 1 else g[:H, :W]
            acc += up * (s ** beta)
        acc -= acc.mean((0, 1), keepdims=True)
        acc /= acc.std() + 1e-6
        if colour:
            mix = np.eye(3, dtype=np.float32) * rng.uniform(0.2, 1.0) + \
                rng.uniform(0.2, 1.0, (3, 3)).astype(np.float32)
            acc = acc @ mix.T
            acc /= acc.std() + 1e-6
        mean = rng.uniform(40, 215, 3).astype(np.float32)
        contrast = rng.uniform(12, 60)
        return mean + contrast * acc

    @staticmethod
    def pattern(rng, H, W):
        y, x = np.mgrid[0:H, 0:W].astype(np.float32)
        th = rng.uniform(0, np.pi)
        period = rng.uniform(3.0, 24.0)
        u = x * np.cos(th) + y * np.sin(th)
        if rng.random() < 0.5:  # stripes
            v = np.sin(2 * np.pi * u / period)
        else:  # checker-ish
            w = -x * np.sin(th) + y * np.cos(th)
            v = np.sin(2 * np.pi * u / period) * np.sin(2 * np.pi * w / period)
            v = np.tanh(3 * v)
        c0 = rng.uniform(0, 255, 3).astype(np.float32)
        c1 = rng.uniform(0, 255, 3).astype(np.float32)
        t = (v[..., None] + 1) / 2
        out = c0 * (1 - t) + c1 * t
        out += rng.standard_normal((H, W, 1)).astype(np.float32) * rng.uniform(0, 4)
        return out

    def photo(self, rng, H, W):
        img = self.photos[rng.integers(len(self.photos))]
        ih, iw = img.shape[:2]
        s = rng.uniform(0.4, 1.6)
        s = max(s, (H + 2) / ih, (W + 2) / iw)
        nh, nw = int(np.ceil(ih * s)), int(np.ceil(iw * s))
        im = _resize(img, nw, nh)
        y0 = rng.integers(0, nh - H + 1)
        x0 = rng.integers(0, nw - W + 1)
        im = im[y0:y0 + H, x0:x0 + W].astype(np.float32)
        if rng.random() < 0.5:
            im = im[:, ::-1]
        if rng.random() < 0.3:
            im = im[::-1]
        im = im[..., rng.permutation(3)] if rng.random() < 0.3 else im
        gain = rng.uniform(0.7, 1.3) * rng.uniform(0.9, 1.1, 3).astype(np.float32)
        return np.ascontiguousarray(im * gain + rng.uniform(-30, 30))

    @staticmethod
    def textureless(rng, H, W):
        kind = rng.choice(["flat", "gradient", "lowcontrast", "overexposed"],
                          p=[0.25, 0.3, 0.3, 0.15])
        c = rng.uniform(0, 255, 3).astype(np.float32)
        if kind == "flat":
            return np.broadcast_to(c, (H, W, 3)).copy()
        if kind == "gradient":
            y, x = np.mgrid[0:H, 0:W].astype(np.float32)
            th = rng.uniform(0, 2 * np.pi)
            g = (x * np.cos(th) + y * np.sin(th)) / max(H, W)
            c1 = rng.uniform(0, 255, 3).astype(np.float32)
            return c + g[..., None] * (c1 - c) * rng.uniform(0.3, 1.0)
        if kind == "lowcontrast":
            n = TextureBank.noise(rng, H, W, colour=rng.random() < 0.5)
            n = (n - n.mean()) / (n.std() + 1e-6)
            return c + n * rng.uniform(0.5, 4.0)
        # over-exposed: bright content pushed far above 255, clipped later
        n = TextureBank.noise(rng, H, W)
        return n * rng.uniform(1.5, 3.0) + rng.uniform(60, 160)

    def sample(self, rng, H, W, probs=(0.4, 0.3, 0.1, 0.2)):
        kind = rng.choice(4, p=probs)
        if kind == 0 and self.photos:
            t = self.photo(rng, H, W)
        elif kind == 1 or (kind == 0 and not self.photos):
            t = self.noise(rng, H, W)
        elif kind == 2:
            t = self.pattern(rng, H, W)
        else:
            t = self.textureless(rng, H, W)
        return np.ascontiguousarray(t, dtype=np.float32)


# ------------------------------------------------------------------------------------------------
# Shapes (analytic masks over continuous left-image coordinates)
# ------------------------------------------------------------------------------------------------

class Shape:
    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class Everything(Shape):
    def contains(self, x, y):
        return np.ones(np.broadcast(x, y).shape, bool)


class Ellipse(Shape):
    def __init__(self, cx, cy, ra, rb, th):
        self.cx, self.cy, self.ra, self.rb = cx, cy, ra, rb
        self.ct, self.st = np.cos(th), np.sin(th)

    def contains(self, x, y):
        u = (x - self.cx) * self.ct + (y - self.cy) * self.st
        v = -(x - self.cx) * self.st + (y - self.cy) * self.ct
        return (u / self.ra) ** 2 + (v / self.rb) ** 2 <= 1.0


class Polygon(Shape):
    """Even-odd rule on the polygon's edges (works for any simple polygon)."""

    def __init__(self, vx, vy):
        self.vx = np.asarray(vx, np.float64)
        self.vy = np.asarray(vy, np.float64)
        self.bbox = (self.vx.min(), self.vx.max(), self.vy.min(), self.vy.max())

    def contains(self, x, y):
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        x, y = np.broadcast_arrays(x, y)
        inside = np.zeros(x.shape, bool)
        x0, x1, y0, y1 = self.bbox
        cand = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        if not cand.any():
            return inside
        px, py = x[cand], y[cand]
        res = np.zeros(px.shape, bool)
        n = len(self.vx)
        for i in range(n):
            ax, ay = self.vx[i], self.vy[i]
            bx, by = self.vx[(i + 1) % n], self.vy[(i + 1) % n]
            if ay == by:
                continue
            cross = (ay > py) != (by > py)
            xi = ax + (py - ay) * (bx - ax) / (by - ay)
            res ^= cross & (px < xi)
        inside[cand] = res
        return inside


class Blob(Shape):
    """Star-shaped smooth blob: inside when |p - c| <= r0 * (1 + sum_k a_k cos(k*phi + p_k))."""

    def __init__(self, cx, cy, r0, amps, phases):
        self.cx, self.cy, self.r0 = cx, cy, r0
        self.amps, self.phases = amps, phases

    def contains(self, x, y):
        dx, dy = x - self.cx, y - self.cy
        r = np.sqrt(dx * dx + dy * dy)
        phi = np.arctan2(dy, dx)
        rad = np.ones_like(r)
        for k, (a, p) in enumerate(zip(self.amps, self.phases), start=2):
            rad = rad + a * np.cos(k * phi + p)
        return r <= self.r0 * rad


def random_shape(rng, H, W, xmax) -> Shape:
    size = min(H, W) * np.exp(rng.uniform(np.log(0.04), np.log(0.45)))
    cx = rng.uniform(-0.1 * W, xmax)
    cy = rng.uniform(-0.1 * H, 1.1 * H)
    kind = rng.choice(["ellipse", "polygon", "blob", "bar"], p=[0.25, 0.35, 0.3, 0.1])
    if kind == "ellipse":
        return Ellipse(cx, cy, size, size * rng.uniform(0.3, 1.0), rng.uniform(0, np.pi))
    if kind == "blob":
        n = rng.integers(1, 5)
        amps = rng.uniform(0, 0.35, n) / np.sqrt(n)
        return Blob(cx, cy, size, amps, rng.uniform(0, 2 * np.pi, n))
    if kind == "bar":
        length = size * rng.uniform(2.0, 5.0)
        width = rng.uniform(1.5, max(2.0, 0.25 * size))
        th = rng.uniform(0, np.pi)
        u = np.array([np.cos(th), np.sin(th)]) * length / 2
        v = np.array([-np.sin(th), np.cos(th)]) * width / 2
        pts = [(cx + su * u[0] + sv * v[0], cy + su * u[1] + sv * v[1])
               for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        return Polygon([p[0] for p in pts], [p[1] for p in pts])
    n = rng.integers(3, 11)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = size * rng.uniform(0.4, 1.0, n)
    return Polygon(cx + rad * np.cos(ang), cy + rad * np.sin(ang))


# ------------------------------------------------------------------------------------------------
# Layers and rendering
# ------------------------------------------------------------------------------------------------

class Layer:
    def __init__(self, shape: Shape, a: float, b: float, c: float, texture: np.ndarray):
        assert abs(b) < 0.9
        self.shape, self.a, self.b, self.c = shape, float(a), float(b), float(c)
        self.tex = texture  # (H, Wt, 3), column j = left x coordinate j

    def disp_left(self, x, y):
        return self.a + self.b * x + self.c * y

    def disp_right(self, xr, y):
        return (self.a + self.b * xr + self.c * y) / (1.0 - self.b)

    def sample(self, xl, yi):
        """Texture at continuous left x (linear along the row) and integer row yi."""
        Wt = self.tex.shape[1]
        xl = np.clip(xl, 0.0, Wt - 1.000001)
        x0 = np.floor(xl).astype(np.int64)
        f = (xl - x0).astype(np.float32)[..., None]
        t0 = self.tex[yi, x0]
        t1 = self.tex[yi, np.minimum(x0 + 1, Wt - 1)]
        return t0 + (t1 - t0) * f


def _plane(rng, d0, xc, yc, box, lo, hi, max_slope):
    """Plane through (xc, yc, d0) with random slopes, shrunk until it stays in [lo, hi] on the
    corners of box=(x0, x1, y0, y1). Returns (a, b, c)."""
    d0 = float(np.clip(d0, lo, hi))
    b = rng.uniform(-max_slope, max_slope) * (rng.random() < 0.85)
    c = rng.uniform(-max_slope, max_slope) * (rng.random() < 0.85)
    x0, x1, y0, y1 = box
    for _ in range(40):
        vals = [d0 + b * (xx - xc) + c * (yy - yc) for xx in (x0, x1) for yy in (y0, y1)]
        if min(vals) >= lo and max(vals) <= hi:
            break
        b *= 0.7
        c *= 0.7
    else:
        b = c = 0.0
    return d0 - b * xc - c * yc, b, c


class SceneGenerator:
    def __init__(self, maxdisp: int = 64, photos: Optional[List[np.ndarray]] = None,
                 max_shapes: int = 10, variant: str = "v1"):
        """variant "v1": the generator of training stages 1-2 and of the held-out set (its random
        stream is unchanged). "v3" (stage 3) adds what the model card's failure analysis asked
        for: thin structures (extra 1-3 px bars and poles), large texture-less planes in front,
        stronger photometric differences between the views (gamma, vignetting), sensor noise
        and JPEG artefacts."""
        if variant not in ("v1", "v3"):
            raise ValueError(f"unknown generator variant {variant!r}")
        self.variant = variant
        self.maxdisp = maxdisp
        self.bank = TextureBank(photos)
        self.max_shapes = max_shapes
        self.lo = 0.3                  # smallest disparity generated
        self.hi = maxdisp - 1.5        # largest disparity generated (< maxdisp - 1)

    # -- scene description -----------------------------------------------------------------------
    def random_layers(self, rng, H, W) -> List[Layer]:
        Wt = W + self.maxdisp + 4
        layers = []
        # background: far plane, usually slanted (ground-plane-like: disparity grows with y)
        u = rng.random()
        if u < 0.15:
            dbg = rng.uniform(self.lo, 3.0)
        elif u < 0.85:
            dbg = rng.uniform(self.lo, 0.6 * self.maxdisp)
        else:
            dbg = rng.uniform(self.lo, self.hi)
        a, b, c = _plane(rng, dbg, W / 2, H / 2, (0, Wt, 0, H), self.lo, self.hi, 0.25)
        layers.append(Layer(Everything(), a, b, c, self.bank.sample(rng, H, Wt)))
        n = rng.integers(0, self.max_shapes + 1)
        for _ in range(n):
            shp = random_shape(rng, H, W, xmax=W + 0.5 * self.maxdisp)
            if isinstance(shp, Polygon):
                x0, x1, y0, y1 = shp.bbox
            elif isinstance(shp, Ellipse):
                r = max(shp.ra, shp.rb)
                x0, x1, y0, y1 = shp.cx - r, shp.cx + r, shp.cy - r, shp.cy + r
            else:
                r = shp.r0 * 1.5
                x0, x1, y0, y1 = shp.cx - r, shp.cx + r, shp.cy - r, shp.cy + r
            xc, yc = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            dc = a + b * xc + c * yc
            d0 = rng.uniform(min(dc + 0.5, self.hi), self.hi)
            if rng.random() < 0.3:  # sometimes close to / crossing the background
                d0 = dc + rng.uniform(-1.0, 4.0)
            pa, pb, pc = _plane(rng, d0, xc, yc, (x0, x1, y0, y1), self.lo, self.hi, 0.35)
            tex = self.bank.sample(rng, H, Wt, probs=(0.45, 0.3, 0.1, 0.15))
            layers.append(Layer(shp, pa, pb, pc, tex))
        if self.variant == "v3":
            layers += self._v3_layers(rng, H, W, Wt, a, b, c)
        return layers

    def _v3_layers(self, rng, H, W, Wt, a, b, c) -> List[Layer]:
        """Stage-3 additions: a large texture-less plane (a wall, a table top) in front of the
        background w.p. 0.35, and 0-4 thin bars / poles 1-3 px wide in front of everything."""
        out = []
        if rng.random() < 0.35:
            size = min(H, W) * rng.uniform(0.45, 0.9)
            cx, cy = rng.uniform(0, W), rng.uniform(0, H)
            n = rng.integers(4, 7)
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            rad = size * rng.uniform(0.7, 1.0, n)
            shp = Polygon(cx + rad * np.cos(ang), cy + rad * np.sin(ang))
            dc = a + b * cx + c * cy
            d0 = rng.uniform(min(dc + 1.0, self.hi), self.hi)
            pa, pb, pc = _plane(rng, d0, cx, cy, shp.bbox, self.lo, self.hi, 0.3)
            out.append(Layer(shp, pa, pb, pc, self.bank.textureless(rng, H, Wt)))
        for _ in range(rng.integers(0, 5)):
            length = min(H, W) * rng.uniform(0.3, 1.2)
            width = rng.uniform(1.0, 3.0)
            cx, cy = rng.uniform(0, W + 0.3 * self.maxdisp), rng.uniform(0, H)
            th = rng.uniform(0, np.pi) if rng.random() < 0.5 else np.pi / 2 + rng.normal(0, 0.1)
            u = np.array([np.cos(th), np.sin(th)]) * length / 2
            v = np.array([-np.sin(th), np.cos(th)]) * width / 2
            pts = [(cx + su * u[0] + sv * v[0], cy + su * u[1] + sv * v[1])
                   for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            shp = Polygon([p[0] for p in pts], [p[1] for p in pts])
            d0 = rng.uniform(0.3 * self.maxdisp, self.hi)
            pa, pb, pc = _plane(rng, d0, cx, cy, shp.bbox, self.lo, self.hi, 0.1)
            out.append(Layer(shp, pa, pb, pc, self.bank.sample(rng, H, Wt)))
        return out

    # -- rendering -------------------------------------------------------------------------------
    @staticmethod
    def render(layers: List[Layer], H: int, W: int) -> Dict[str, np.ndarray]:
        """Exact rendering of both views (float32 colours, no photometric effects)."""
        yy, xx = np.mgrid[0:H, 0:W]
        xf = xx.astype(np.float64)
        yf = yy.astype(np.float64)
        # left view
        dl = np.full((H, W), -np.inf)
        idl = np.zeros((H, W), np.int32)
        for k, L in enumerate(layers):
            d = L.disp_left(xf, yf)
            m = L.shape.contains(xf, yf) & (d > dl)
            dl[m] = d[m]
            idl[m] = k
        left = np.zeros((H, W, 3), np.float32)
        for k, L in enumerate(layers):
            m = idl == k
            if m.any():
                left[m] = L.tex[yy[m], xx[m]]
        # right view
        dr = np.full((H, W), -np.inf)
        idr = np.zeros((H, W), np.int32)
        for k, L in enumerate(layers):
            d = L.disp_right(xf, yf)
            m = L.shape.contains(xf + d, yf) & (d > dr)
            dr[m] = d[m]
            idr[m] = k
        right = np.zeros((H, W, 3), np.float32)
        for k, L in enumerate(layers):
            m = idr == k
            if m.any():
                right[m] = L.sample(xf[m] + dr[m], yy[m])
        # occlusion: left point projected to x_r = x - d must be the front surface there
        xr = xf - dl
        noc = xr >= 0.0
        for k, L in enumerate(layers):
            dk = L.disp_right(xr, yf)
            hides = (idl != k) & (dk > dl + 1e-6) & L.shape.contains(xr + dk, yf)
            noc &= ~hides
        return {"left": left, "right": right, "disp": dl.astype(np.float32),
                "disp_right": dr.astype(np.float32), "noc": noc,
                "layer_left": idl, "layer_right": idr}

    @staticmethod
    def photometric(rng, left, right):
        """Per-view gain/colour/offset differences, shared blur, noise, clipping, uint8."""
        sigma_blur = rng.uniform(0.0, 0.8) if rng.random() < 0.5 else 0.0
        glob_gain = rng.uniform(0.8, 1.25) if rng.random() < 0.3 else 1.0
        out = []
        for i, img in enumerate((left, right)):
            img = img * glob_gain
            if i == 1:
                img = img * rng.uniform(0.93, 1.07) * rng.uniform(0.97, 1.03, 3) \
                    + rng.uniform(-6, 6)
            if sigma_blur > 0.05 and cv2 is not None:
                img = cv2.GaussianBlur(img, (0, 0), sigma_blur)
            img = img + rng.standard_normal(img.shape).astype(np.float32) * rng.uniform(0, 3.0)
            out.append(img)
        return out

    @staticmethod
    def photometric_v3(rng, left, right):
        """Stage-3 photometric effects on the float views: per-view gamma, vignetting, and
        signal-dependent sensor noise (shot + read noise)."""
        out = []
        H, W = left.shape[:2]
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        for img in (left, right):
            if rng.random() < 0.4:
                g = rng.uniform(0.8, 1.25)
                img = 255.0 * (np.clip(img, 0, None) / 255.0) ** g
            if rng.random() < 0.3:
                r2 = ((xx - W / 2) ** 2 + (yy - H / 2) ** 2) / (0.25 * (W * W + H * H))
                img = img * (1.0 - rng.uniform(0.05, 0.35) * r2)[..., None]
            if rng.random() < 0.5:
                shot = rng.uniform(0.0, 0.6)
                read = rng.uniform(0.5, 4.0)
                sd = np.sqrt(np.clip(img, 0, None) * shot + read * read)
                img = img + rng.standard_normal(img.shape).astype(np.float32) * sd
            out.append(img.astype(np.float32))
        return out

    def sample(self, rng, H: int, W: int, photometric: bool = True,
               layers: Optional[List[Layer]] = None) -> Dict[str, np.ndarray]:
        if layers is None:
            layers = self.random_layers(rng, H, W)
        s = self.render(layers, H, W)
        left, right = s["left"], s["right"]
        if photometric:
            left, right = self.photometric(rng, left, right)
            if self.variant == "v3":
                left, right = self.photometric_v3(rng, left, right)
        s["left_f"], s["right_f"] = left, right  # float, before quantization
        s["left"] = np.clip(np.rint(left), 0, 255).astype(np.uint8)
        s["right"] = np.clip(np.rint(right), 0, 255).astype(np.uint8)
        if photometric and self.variant == "v3" and cv2 is not None and rng.random() < 0.3:
            q = int(rng.integers(35, 95))  # JPEG artefacts, both views, same quality
            for k in ("left", "right"):
                ok, enc = cv2.imencode(".jpg", s[k][..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, q])
                s[k] = np.ascontiguousarray(cv2.imdecode(enc, cv2.IMREAD_COLOR)[..., ::-1])
        s["depth"] = (D_MIN / np.maximum(s["disp"], D_MIN)).astype(np.float32)
        return s


def make_fixed_set(n: int, H: int, W: int, maxdisp: int = 64, seed: int = 12345,
                   gen: Optional[SceneGenerator] = None):
    """Held-out set: a deterministic list of samples (fixed seed, independent of training RNG)."""
    gen = gen or SceneGenerator(maxdisp)
    rng = np.random.default_rng(seed)
    return [gen.sample(rng, H, W) for _ in range(n)]


def colorize_disp(d: np.ndarray, maxdisp: float, invalid=None) -> np.ndarray:
    t = np.clip(np.nan_to_num(d, nan=0.0, posinf=0.0) / maxdisp, 0, 1)
    if cv2 is not None:
        img = cv2.applyColorMap((t * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    else:
        img = np.stack([t, t, t], -1) * 255
    img = np.ascontiguousarray(img, dtype=np.uint8)
    if invalid is not None:
        img[invalid] = 0
    return img


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="/tmp/synth_preview")
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--H", type=int, default=128)
    ap.add_argument("--W", type=int, default=256)
    ap.add_argument("--maxdisp", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from PIL import Image
    import time
    os.makedirs(args.out, exist_ok=True)
    gen = SceneGenerator(args.maxdisp)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    for i in range(args.n):
        s = gen.sample(rng, args.H, args.W)
        row = np.concatenate([s["left"], s["right"], colorize_disp(s["disp"], args.maxdisp),
                              np.repeat((s["noc"][..., None] * 255).astype(np.uint8), 3, 2)], 1)
        Image.fromarray(row).save(os.path.join(args.out, f"scene_{i:03d}.png"))
    print(f"{args.n} scenes in {time.time() - t0:.2f} s -> {args.out}")


if __name__ == "__main__":
    main()
