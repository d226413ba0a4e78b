#!/usr/bin/python3
"""Export a training checkpoint as models/dvanet_synth.safetensors and write models/MODEL_CARD.md.

usage: /usr/bin/python3 tools/train/finish.py [--ckpt /work/train_run/ckpt_last.pt]
                                              [--models models] [--threads 1]

1. safetensors, written here with numpy (no safetensors package): 8-byte little-endian header
   length N, N bytes of JSON {name: {"dtype", "shape", "data_offsets": [begin, end]}} with the keys
   sorted, padded with spaces to a multiple of 8, then the tensors back to back in key order
   (no gaps).  float32 tensors are stored as "F16" (IEEE half, round-to-nearest-even, overflow
   is an error), num_batches_tracked as "I64".  A "__metadata__" entry states maxdisp (the range
   trained for: the C++ library uses it when no maxdisp is asked for), trained_on, input, note;
   besides it the header holds exactly the 513 tensors of shared/dvanet_state_dict.tsv (checked,
   with shapes).  The file is read back
   and verified.
2. Evaluation of the float16-rounded weights (what a reader of the file gets) on the held-out
   synthetic set and on the Motorcycle pair, next to OpenCV StereoSGBM / StereoBM.
3. models/MODEL_CARD.md and models/dvanet_synth_failures.png (Motorcycle and the worst held-out
   scene: left image / DVANet / StereoSGBM / ground truth).
"""
from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import platform
import struct
import sys
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import evaluate as E  # noqa: E402  (sets up sys.path for reference / synth)
import synth  # noqa: E402
from dvanet_ref import DVANet  # noqa: E402

TSV_CANDIDATES = [os.path.join(REPO, "..", "shared", "dvanet_state_dict.tsv"),
                  os.path.join(REPO, "shared", "dvanet_state_dict.tsv"),
                  "/work/shared/dvanet_state_dict.tsv"]


def read_tsv():
    for p in TSV_CANDIDATES:
        if os.path.exists(p):
            rows = {}
            with open(p) as f:
                next(f)
                for line in f:
                    if line.strip():
                        k, dt, shape = line.rstrip("\n").split("\t")
                        shp = [] if shape == "scalar" else [int(s) for s in shape.split("x")]
                        rows[k] = (dt, shp)
            return rows, os.path.normpath(p)
    raise FileNotFoundError("dvanet_state_dict.tsv not found")


# ------------------------------------------------------------------------------------------------
# safetensors
# ------------------------------------------------------------------------------------------------

F16_MAX = 65504.0


def fits_f16(t: torch.Tensor) -> bool:
    """Whether a float tensor is stored as F16 (all finite values within the F16 range)."""
    return bool(t.detach().abs().max() <= F16_MAX) if t.numel() else True


def to_numpy_for_export(t: torch.Tensor):
    a = t.detach().cpu().numpy()
    if a.dtype == np.int64:
        return np.array(a, dtype="<i8", order="C"), "I64"
    if a.dtype in (np.float32, np.float64):
        if not fits_f16(t):  # e.g. a BatchNorm running_var beyond 65504: stored exactly as F32
            return np.array(a, dtype="<f4", order="C"), "F32"
        return np.array(a.astype("<f2"), order="C"), "F16"
    raise TypeError(f"unsupported dtype {a.dtype}")


def write_safetensors(path: str, sd: dict, metadata: dict = None):
    keys = sorted(sd)
    header = {}
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    blobs = []
    off = 0
    for k in keys:
        a, dt = to_numpy_for_export(sd[k])
        b = a.tobytes()
        header[k] = {"dtype": dt, "shape": list(a.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    hj = json.dumps(header, separators=(",", ":"), sort_keys=True).encode("utf-8")
    hj += b" " * ((-len(hj)) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(hj)))
        f.write(hj)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)


def read_safetensors(path: str) -> dict:
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n].decode("utf-8"))
    base = 8 + n
    out = {}
    expect = 0
    header.pop("__metadata__", None)
    for k in sorted(header):
        h = header[k]
        b, e = h["data_offsets"]
        assert b == expect, f"gap/overlap at {k}"
        expect = e
        dt = {"F16": "<f2", "I64": "<i8", "F32": "<f4"}[h["dtype"]]
        a = np.frombuffer(data, dtype=dt, count=(e - b) // np.dtype(dt).itemsize, offset=base + b)
        out[k] = (h["dtype"], a.reshape(h["shape"]))
    assert base + expect == len(data), "trailing bytes"
    return out


def read_metadata(path: str) -> dict:
    with open(path, "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        return json.loads(f.read(n).decode("utf-8")).get("__metadata__", {})


def export(sd: dict, path: str, metadata: dict = None):
    tsv, tsv_path = read_tsv()
    got = {k: ("int64" if v.dtype == torch.int64 else "float32", list(v.shape)) for k, v in
           sd.items()}
    if set(got) != set(tsv):
        raise RuntimeError(f"key mismatch: missing {sorted(set(tsv) - set(got))[:5]} extra "
                           f"{sorted(set(got) - set(tsv))[:5]}")
    for k, (dt, shp) in tsv.items():
        if got[k] != (dt, shp):
            raise RuntimeError(f"{k}: tsv {dt} {shp}, model {got[k]}")
    write_safetensors(path, sd, metadata)
    back = read_safetensors(path)
    if metadata:
        assert read_metadata(path) == {str(k): str(v) for k, v in metadata.items()}
    assert len(back) == len(tsv) == 513, len(back)
    max_rel = 0.0
    for k, (dt, a) in back.items():
        ref = sd[k].detach().numpy()
        assert list(a.shape) == list(ref.shape)
        if dt == "I64":
            assert np.array_equal(a, ref)
        else:
            e = np.abs(a.astype(np.float64) - ref).max() / (np.abs(ref).max() + 1e-30)
            max_rel = max(max_rel, float(e))
    sha = hashlib.sha256(open(path, "rb").read()).hexdigest()
    f32 = sorted(k for k, (dt, _) in back.items() if dt == "F32")
    return {"keys": len(back), "bytes": os.path.getsize(path), "sha256": sha,
            "max_rel_rounding": max_rel, "tsv": tsv_path, "f32": f32}


def fp16_rounded_model(sd: dict, maxdisp: int):
    m = DVANet(maxdisp)
    sd16 = {k: (v.half().float() if v.is_floating_point() and fits_f16(v) else v) for k, v in sd.items()}
    m.load_state_dict(sd16, strict=True)
    m.eval()
    return m


# ------------------------------------------------------------------------------------------------
# analysis
# ------------------------------------------------------------------------------------------------

def texture_strength(img_u8: np.ndarray, win: int = 9) -> np.ndarray:
    """Local std of the grey image in a win x win window (grey levels)."""
    import cv2
    g = cv2.cvtColor(img_u8, cv2.COLOR_RGB2GRAY).astype(np.float32)
    m = cv2.blur(g, (win, win))
    m2 = cv2.blur(g * g, (win, win))
    return np.sqrt(np.maximum(m2 - m * m, 0))


def discontinuities(gt: np.ndarray, jump: float = 1.0, radius: int = 3) -> np.ndarray:
    """Pixels within `radius` px of a neighbour pair whose GT differs by > jump (unknown GT
    counts as a jump)."""
    import cv2
    g = np.where(np.isfinite(gt), gt, -1000.0)
    e = np.zeros(gt.shape, bool)
    dx = np.abs(np.diff(g, axis=1)) > jump
    dy = np.abs(np.diff(g, axis=0)) > jump
    e[:, :-1] |= dx
    e[:, 1:] |= dx
    e[:-1] |= dy
    e[1:] |= dy
    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.dilate(e.astype(np.uint8), k) > 0


def binned(pred, gt, maxdisp, masks: dict):
    rows = []
    for name, m in masks.items():
        r = E.metrics(pred, gt, maxdisp, m)
        rows.append((name, r))
    return rows


def colorize(d, maxdisp, invalid=None):
    return synth.colorize_disp(d, maxdisp, invalid)


def panel_png(path, rows, target_kb=300):
    """rows: list of lists of HxWx3 uint8 panels (same height within a row)."""
    from PIL import Image
    sep = 4
    lines = []
    width = max(sum(p.shape[1] for p in r) + sep * (len(r) - 1) for r in rows)
    for r in rows:
        h = max(p.shape[0] for p in r)
        line = np.full((h, width, 3), 255, np.uint8)
        x = 0
        for p in r:
            line[:p.shape[0], x:x + p.shape[1]] = p
            x += p.shape[1] + sep
        lines.append(line)
        lines.append(np.full((sep, width, 3), 255, np.uint8))
    img = Image.fromarray(np.concatenate(lines[:-1], 0))
    for scale in (1.0, 0.8, 0.65, 0.5):
        im = img if scale == 1.0 else img.resize((int(img.width * scale),
                                                  int(img.height * scale)), Image.BILINEAR)
        q = im.quantize(colors=256, method=Image.MEDIANCUT, dither=Image.NONE)
        buf = io.BytesIO()
        q.save(buf, "PNG", optimize=True)
        if buf.tell() <= target_kb * 1024:
            break
    with open(path, "wb") as f:
        f.write(buf.getvalue())
    return os.path.getsize(path)


def cpu_info():
    name, n = "unknown", 0
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    name = line.split(":", 1)[1].strip()
                    n += 1
    except OSError:
        pass
    return name, n


def fmt(r):
    return f"{r['epe']:.3f} / {r['bad2']:.2f} / {r['bad4']:.2f}"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--ckpt", default="/work/train_run/ckpt_last.pt")
    ap.add_argument("--models", default=os.path.join(REPO, "models"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--heldout-n", type=int, default=0, help="0: as in training")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    os.makedirs(args.models, exist_ok=True)

    ck = torch.load(args.ckpt, map_location="cpu", weights_only=False)
    sd = ck["model"]
    st = ck["state"]
    cfg = st["config"]
    maxdisp = cfg["maxdisp"]
    step, total = st["step"], st["total_steps"]
    finished = "finished" in st
    st_path = os.path.join(args.models, "dvanet_synth.safetensors")
    meta = {"format": "pt", "maxdisp": str(maxdisp),
            "trained_on": "synthetic stereo scenes (tools/synth/synth.py), "
                          f"{cfg['crop']} crops, disparities below {maxdisp} px; no real images",
            "input": "rgb, normalised (x/255-0.5)/0.5, padded top/right with -1 to a multiple of 32",
            "note": f"dvanet-cl bundled model, step {step} of the last stage; models/MODEL_CARD.md"}
    ex = export(sd, st_path, meta)
    print(f"exported {st_path}: {ex}")

    model = fp16_rounded_model(sd, maxdisp)
    # held-out synthetic set (same as training's)
    hh, hw = (int(v) for v in cfg["heldout_crop"].split("x"))
    n_held = args.heldout_n or cfg["heldout_n"]
    gen = synth.SceneGenerator(maxdisp)
    held = synth.make_fixed_set(n_held, hh, hw, maxdisp, seed=12345, gen=gen)
    t0 = time.time()
    hm, P = E.eval_heldout(model, held, maxdisp)
    t_held = time.time() - t0
    G = np.stack([s["disp"] for s in held])
    N = np.stack([s["noc"] for s in held])
    T = np.stack([texture_strength(s["left"]) for s in held])
    xs = np.broadcast_to(np.arange(hw)[None, None, :], G.shape)
    SG = np.stack([E.run_sgbm(x["left"], x["right"])[0] for x in held])
    held_masks = {
        "all": None, "non-occluded": N, "occluded / out of right view": ~N,
        "texture-less (local std < 2 levels)": T < 2.0,
        "weak texture (2-8)": (T >= 2.0) & (T < 8.0), "textured (>= 8)": T >= 8.0,
        "d < 16": G < 16, "16 <= d < 32": (G >= 16) & (G < 32),
        "32 <= d < 48": (G >= 32) & (G < 48), "d >= 48": G >= 48,
        "left border x < d": xs < G, "x >= d": xs >= G}
    held_bins = binned(P, G, maxdisp, held_masks)
    held_sg = binned(SG, G, maxdisp, held_masks)

    # motorcycle
    left, right, gt = E.load_motorcycle()
    t0 = time.time()
    mm, disp = E.eval_motorcycle(model, maxdisp, (left, right, gt))
    t_moto = time.time() - t0
    model32 = DVANet(maxdisp)
    model32.load_state_dict(sd)
    model32.eval()
    m32, disp32 = E.eval_motorcycle(model32, maxdisp, (left, right, gt))
    fp16_diff = float(np.abs(disp32 - disp).max())
    sg, sg_dens = E.run_sgbm(left, right)
    bm, bm_dens = E.run_bm(left, right)
    # full size (741x500) at the model's own maxdisp: what `dvanet_cl left.png right.png` runs
    t0 = time.time()
    fl, fr, fgt = E.load_motorcycle_full()
    fdisp, _ = E.predict(model, fl, fr)
    t_full = time.time() - t0
    full = {"model": E.metrics(fdisp, fgt, 10 ** 6)}
    for nd in (64, 128):
        d_, dens_ = E.run_sgbm_n(fl, fr, nd)
        full[f"sgbm{nd}"] = dict(E.metrics(d_, fgt, 10 ** 6), density=dens_)
    print(f"full size: {full} ({t_full:.0f} s)")
    ms, mb = E.metrics(sg, gt, maxdisp), E.metrics(bm, gt, maxdisp)
    Tm = texture_strength(left)
    moto_valid = np.isfinite(gt)
    edges = discontinuities(gt)
    moto_masks = {
        "texture-less (local std < 2)": Tm < 2.0, "weak texture (2-8)": (Tm >= 2) & (Tm < 8),
        "textured (>= 8)": Tm >= 8, "d < 20": gt < 20, "d >= 20": gt >= 20,
        "within 3 px of a GT jump > 1 px (or unknown GT)": edges,
        "away from GT jumps": ~edges}
    moto_bins = binned(disp, gt, maxdisp, moto_masks)
    sg_bins = binned(sg, gt, maxdisp, moto_masks)

    # picture: motorcycle row, worst held-out scene row
    inv = ~moto_valid
    row1 = [left, colorize(disp, 40), colorize(sg, 40), colorize(gt, 40, inv)]
    per = [np.abs(P[i] - G[i]).mean() for i in range(len(held))]
    wi = int(np.argmax(per))
    s = held[wi]
    sgs, _ = E.run_sgbm(s["left"], s["right"])
    up = lambda a: np.repeat(np.repeat(a, 2, 0), 2, 1)  # noqa: E731
    row2 = [up(s["left"]), up(colorize(P[wi], maxdisp)), up(colorize(sgs, maxdisp)),
            up(colorize(s["disp"], maxdisp))]
    png = os.path.join(args.models, "dvanet_synth_failures.png")
    png_bytes = panel_png(png, [row1, row2])

    cpu, ncpu = cpu_info()
    # Earlier stages (train.py --init-from): oldest first, each {config, step, train_time_s, history}.
    stages = []
    node = st.get("init_from")
    while node:
        stages.insert(0, node)
        node = node.get("init_from")
    hist = []
    off = 0
    for sg_ in stages:
        hist += [dict(h, step=h["step"] + off) for h in sg_.get("history", [])]
        off += sg_["step"]
    hist += [dict(h, step=h["step"] + off) for h in st.get("history", [])]
    total_all = off + total
    step_all = off + step
    time_all = sum(sg_["train_time_s"] for sg_ in stages) + st["train_time_s"]
    pick = []
    if hist:
        idx = sorted(set([0] + [int(len(hist) * f) for f in (0.25, 0.5, 0.75)] + [len(hist) - 1]))
        pick = [hist[i] for i in idx if i < len(hist)]
    sps = [h["s_per_step"] for h in hist[1:]] or [float("nan")]
    med_sps = float(np.median(sps))

    early = "" if finished else (
        f"> **EARLY CHECKPOINT.** These weights are from step {step} of {total} of a training run "
        f"that was still going when this card was written (`{args.ckpt}`). They are NOT the "
        f"final model: rerun `tools/train/finish.py` when the run has ended (see "
        f"tools/train/README.md).\n\n")
    lines = []
    A = lines.append
    full_rows = ["| method | EPE (px) | bad-1 (%) | bad-2 (%) | bad-4 (%) |", "|---|---|---|---|---|"]
    for k, lab in (("model", f"DVANet (this model, maxdisp {maxdisp}, fp16-rounded weights)"),
                   ("sgbm64", "StereoSGBM, 64 disparities, densified"),
                   ("sgbm128", "StereoSGBM, 128 disparities, densified")):
        r = full[k]
        full_rows.append(f"| {lab} | {r['epe']:.3f} | {r['bad1']:.2f} | {r['bad2']:.2f} | {r['bad4']:.2f} |")
    A("# DVANet trained on synthetic stereo (`dvanet_synth.safetensors`)\n")
    A(early)
    A("A DVANet (`tools/reference/dvanet_ref.py`, the 513-tensor layout of the original code, "
      "5,124,298 parameters) trained from scratch on a 2-core CPU, on procedurally "
      "generated stereo pairs with exact ground truth (`tools/synth/synth.py`). It exists to "
      "give the OpenCL library a realistic (non-random) set of weights for tests and demos. It "
      "is small-compute and synthetic-only: do not expect the paper's accuracy.\n")
    A("## File\n")
    A(f"- `models/dvanet_synth.safetensors`: {ex['keys']} tensors (exactly the keys and shapes "
      f"of `shared/dvanet_state_dict.tsv`), float32 parameters and BatchNorm statistics stored "
      f"as **F16**"
      + (f" except {', '.join('`' + k + '`' for k in ex['f32'])} (values beyond the F16 range, "
         f"stored exactly as **F32**)" if ex['f32'] else "")
      + f", `num_batches_tracked` as **I64**; keys sorted, tensors contiguous in key "
      f"order, header padded with spaces to 8 bytes, `__metadata__` with `maxdisp` = {maxdisp} "
      f"(what `dvanet_cl` uses without `--maxdisp`), `trained_on`, `input`, `note`. "
      f"{ex['bytes']:,} bytes, "
      f"sha256 `{ex['sha256']}`.")
    A(f"- float16 rounding: max relative error per tensor {ex['max_rel_rounding']:.2e}; "
      f"Motorcycle disparity of the float16-rounded weights vs the float32 checkpoint: max "
      f"|diff| {fp16_diff:.3g} px (all metrics below use the float16-rounded weights, run in "
      f"float32).")
    A(f"- Trained for `maxdisp = {maxdisp}` (stored in the file's metadata; dvanet-cl uses it "
      f"when no `--maxdisp` is given). Inputs: RGB, `(x/255 - 0.5)/0.5`, padded on the top rows "
      f"and right columns with -1 to a multiple of 32 (docs/design.md, \"Padding and cropping\").")
    A(f"- Checkpoint: step {step} / {total} of the last stage ({step_all} steps in all), "
      f"`{args.ckpt}` (float32 state_dict + optimizer, outside git).\n")
    A("## Motorcycle at full size, with the CLI's defaults\n")
    A(f"The pair as shipped (741x500, {full['model']['n']:,} pixels with ground truth), the model "
      f"at its own maxdisp ({maxdisp}: what `dvanet_cl left.png right.png` runs with no option), "
      f"all ground-truth pixels (no disparity cut-off); StereoSGBM with the parameters of "
      f"`tools/train/evaluate.py` and invalid pixels filled from their row neighbours. Computed by "
      f"`finish.py` with the reference network ({t_full:.0f} s on the CPU).\n")
    lines.extend(full_rows)
    A("")
    A("## Training data\n")
    A("Every step draws fresh scenes from `tools/synth/synth.py` (scene k of step s from "
      "`numpy.random.default_rng([seed, s])`): a slanted background plane plus 0-10 foreground "
      "shapes (polygons, ellipses, smooth blobs, thin bars), each a plane in disparity space "
      "`d = a + b x + c y`, composited with the larger disparity in front, the right view "
      "rendered by an exact analytic forward warp (sub-pixel, linear interpolation along rows). "
      "Textures: multi-scale procedural noise, crops of the photographs shipped with Debian's "
      "python3-skimage (astronaut, coffee, chelsea, rocket, brick, grass, gravel, camera, coins, "
      "moon, ihc, hubble, retina, ...; never the Motorcycle pair), stripes/checkers, and "
      "texture-less content (flat, gradients, low contrast, over-exposed and clipped). "
      "Photometric differences between views (gain +-7 %, colour +-3 %, offset +-6 levels), a "
      "shared blur for half of the scenes, Gaussian noise sigma 0-3 levels, 8-bit quantization. "
      f"Disparities {gen.lo} to {gen.hi} px. Depth target `Z = 1.0 / max(d, 1.0)` "
      "(d_min = 1.0, the paper's Scene Flow value; d < 1 px clipped for this target only).\n")
    A(f"Held-out set: {n_held} scenes at {cfg['heldout_crop']}, seed 12345, never trained on.\n")
    A("## Training recipe\n")
    if stages:
        A(f"{len(stages) + 1} stages, {total_all} steps in all; each stage is a full OneCycle "
          f"schedule of its own (warm-up, linear anneal) with a fresh AdamW state, started from "
          f"the previous stage's weights (`tools/train/train.py --init-from`), on fresh scenes "
          f"(its own data seed):\n")
        for i, sg_ in enumerate(stages):
            c = sg_["config"]
            A(f"- Stage {i + 1}: {sg_['step']} steps, crop {c['crop']}, batch {c['batch']}, data "
              f"seed {c['seed']}, {c['threads']} thread(s), {sg_['train_time_s'] / 3600:.2f} h "
              f"({sg_.get('started')} to {sg_.get('finished')}).")
        A(f"- Stage {len(stages) + 1}: {total} steps, crop {cfg['crop']}, batch {cfg['batch']}, "
          f"data seed {cfg['seed']}, {cfg['threads']} thread(s), {st['train_time_s'] / 3600:.2f} h.\n")
    A(f"- Crop {cfg['crop']} (scenes generated at that size), batch {cfg['batch']}, "
      f"maxdisp {maxdisp}, {total} steps in the last stage "
      f"({'fixed' if cfg.get('steps') else 'sized from a ' + str(int(cfg['time_budget'])) + ' s wall-clock budget after ' + str(st.get('calib_steps')) + ' calibration steps at lr max/25'}).")
    A(f"- AdamW (weight decay {cfg['weight_decay']}), OneCycleLR max lr {cfg['max_lr']}, "
      f"anneal 'linear', pct_start 0.3, div 25, final div 1e4; gradient clipping at "
      f"{cfg['clip']}.")
    A("- Loss: smooth-L1 on the prior disparity, the final disparity and the normalized depth, "
      "each divided by its own detached value, summed (paper eq. total loss), over pixels with "
      "0 < d_gt < maxdisp, occluded pixels included (exact GT there).")
    train_torch = "?"
    logp = os.path.join(os.path.dirname(os.path.abspath(args.ckpt)), "train.log")
    if os.path.exists(logp):
        import re
        found = re.findall(r"torch (\S+), threads (\d+)", open(logp).read())
        if found:
            train_torch = found[-1][0]
    A(f"- Seed {cfg['seed']}; the last stage trained with torch {train_torch}, "
      f"{cfg['threads']} thread(s); this export and its evaluation ran torch {torch.__version__}.\n")
    A("## Compute\n")
    A(f"- Hardware: {cpu} ({ncpu} logical CPUs visible, shared with other jobs), no GPU; "
      f"{platform.platform()}.")
    A(f"- Train time: {time_all / 3600:.2f} h of step compute over all stages "
      f"(median {med_sps:.2f} s/step wall, including contention); the last stage started "
      f"{st.get('started')}{', finished ' + st['finished'] if finished else ', still running'}.\n")
    if pick:
        A("| step | lr | smooth-L1 D0 | smooth-L1 D1 | smooth-L1 Z | train EPE (px) |")
        A("|---|---|---|---|---|---|")
        for h in pick:
            A(f"| {h['step']} | {h['lr']:.2e} | {h['l_prior']:.3f} | {h['l_disp']:.3f} | "
              f"{h['l_depth']:.4f} | {h['epe']:.3f} |")
        A("")
    A("## Results\n")
    A(f"### Held-out synthetic ({n_held} scenes, {cfg['heldout_crop']}, valid 0.1 < d < {maxdisp})\n")
    A("| pixels | DVANet EPE (px) / bad-2.0 (%) / bad-4.0 (%) | StereoSGBM (filled), same |")
    A("|---|---|---|")
    for (name, r), (_, r2) in zip(held_bins, held_sg):
        if r["n"]:
            A(f"| {name} ({r['n']} px) | {fmt(r)} | {fmt(r2)} |")
    A("")
    A("### Middlebury 2014 Motorcycle (skimage copy), 370x250\n")
    A("Images resized 741x500 -> 370x250 with PIL bilinear (as `shared/official_fixture`), GT "
      "resampled at the same pixel centres (bilinear where the 4 neighbours are known) and "
      "multiplied by 370/741; network input padded to 384x256 (top/right, -1), output cropped "
      f"back. Valid: known GT and 0.1 < d < {maxdisp} ({mm['n']} px). The pair was never used "
      "for training or model selection.\n")
    A("| method | EPE (px) / bad-2.0 (%) / bad-4.0 (%) | density |")
    A("|---|---|---|")
    A(f"| DVANet synthetic (this file, step {step_all}) | {fmt(mm)} | 100 % |")
    A(f"| OpenCV StereoSGBM | {fmt(ms)} | {100 * sg_dens:.1f} % (filled) |")
    A(f"| OpenCV StereoBM | {fmt(mb)} | {100 * bm_dens:.1f} % (filled) |")
    A("")
    A(f"- StereoSGBM (OpenCV {__import__('cv2').__version__}), on RGB: "
      + ", ".join(f"{k}={v}" for k, v in E.SGBM_PARAMS.items()) + ".")
    A("- StereoBM, on grey (cv2 RGB2GRAY): " + ", ".join(f"{k}={v}" for k, v in
                                                         E.BM_PARAMS.items()) + ".")
    A("- Pixels the OpenCV matchers leave invalid (negative output, including the left "
      "64-column band) are filled with the smaller of the nearest valid disparities to the "
      "left and right on the same row (KITTI-devkit style), so all three rows score the same "
      "pixels; density is the fraction the matcher produced itself.")
    A(f"- DVANet forward at 384x256 took {t_moto:.0f} s on {args.threads} CPU thread(s) "
      f"(PyTorch reference); held-out set {t_held:.0f} s.\n")
    A("| Motorcycle region | DVANet EPE (px) / bad-2.0 (%) / bad-4.0 (%) | StereoSGBM (filled), same |")
    A("|---|---|---|")
    for (name, r), (_, r2) in zip(moto_bins, sg_bins):
        if r["n"]:
            A(f"| {name} ({r['n']} px) | {fmt(r)} | {fmt(r2)} |")
    A("")
    A("## Known failure cases\n")
    A("![failures](dvanet_synth_failures.png)\n")
    A(f"Top row: Motorcycle left image, DVANet disparity, StereoSGBM (filled), ground truth "
      f"(black = unknown), colour scale 0-40 px. Bottom row: the worst held-out synthetic scene "
      f"(#{wi}, EPE {per[wi]:.2f} px), same panels, scale 0-{maxdisp} px, shown at 2x.\n")
    occ = dict(held_bins)
    A(f"- Occluded / out-of-view pixels (no match exists): held-out EPE "
      f"{occ['occluded / out of right view']['epe']:.2f} px vs "
      f"{occ['non-occluded']['epe']:.2f} px non-occluded; left border band x < d: "
      f"{occ['left border x < d']['epe']:.2f} px.")
    A(f"- Texture-less regions (local grey std < 2 levels): held-out EPE "
      f"{occ['texture-less (local std < 2 levels)']['epe']:.2f} px vs "
      f"{occ['textured (>= 8)']['epe']:.2f} px on textured pixels (SGBM: "
      f"{dict(held_sg)['texture-less (local std < 2 levels)']['epe']:.2f} vs "
      f"{dict(held_sg)['textured (>= 8)']['epe']:.2f}).")
    A(f"- Large disparities: EPE {occ['d >= 48']['epe']:.2f} px for d >= 48 vs "
      f"{occ['d < 16']['epe']:.2f} px for d < 16 and {occ['16 <= d < 32']['epe']:.2f} px for "
      f"16 <= d < 32 (with {cfg['crop']} training crops few pixels have the full 64-px search "
      f"range inside the image, a likely cause).")
    mb_ = dict(moto_bins)
    sb_ = dict(sg_bins)
    ke, ka = "within 3 px of a GT jump > 1 px (or unknown GT)", "away from GT jumps"
    A(f"- Motorcycle, depth discontinuities and thin structures: EPE {mb_[ke]['epe']:.2f} px "
      f"within 3 px of a GT jump vs {mb_[ka]['epe']:.2f} px away from them (SGBM "
      f"{sb_[ke]['epe']:.2f} vs {sb_[ka]['epe']:.2f}); the picture shows how much of the "
      f"wheels, spokes and shelf structure survives.")
    A("- Domain gap: trained only on layered planar synthetic scenes (no curved surfaces, no "
      "real camera effects, no specularities); compare the Motorcycle row of the picture (thin "
      "structures: spokes, cables, shelf edges). Small crops and a short single-CPU schedule "
      "limit accuracy; SGBM beats this model wherever the table above says so.")
    A("")
    A("## Reproduce\n")
    A("See `tools/train/README.md` (training commands of both stages, resume, and this export: "
      f"`/usr/bin/python3 tools/train/finish.py --ckpt {args.ckpt}`).")
    A(f"\n_Card written {time.strftime('%Y-%m-%d %H:%M:%S')} by tools/train/finish.py._")
    card = os.path.join(args.models, "MODEL_CARD.md")
    with open(card, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {card}, {png} ({png_bytes} bytes)")
    print(json.dumps({"step": step_all, "total": total_all, "heldout": hm, "motorcycle": mm,
                      "sgbm": ms, "bm": mb}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
