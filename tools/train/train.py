#!/usr/bin/python3
"""Train the reference DVANet (tools/reference/dvanet_ref.py) on synthetic stereo (tools/synth).

Recipe (paper, "Implementation Details" and "Loss Function"):
* AdamW, weight decay 1e-4; OneCycleLR, anneal_strategy='linear', max lr 1.4e-3 (other
  OneCycle parameters at PyTorch defaults: pct_start 0.3, div_factor 25, final_div_factor 1e4);
  gradient clipping at global norm 1.0.
* Losses: smooth-L1 (beta 1) on the prior disparity D0, the final disparity D1 and the
  normalized depth map Z, each divided by its own detached value and summed:
      L = L_D0 / L_D0.detach() + L_D1 / L_D1.detach() + L_Z / L_Z.detach().
  Pixels: 0 < d_gt < maxdisp for all three terms, occluded pixels INCLUDED (the synthetic ground
  truth is exact everywhere, as in Scene Flow; the depth branch is monocular, so occlusion in the
  right view is irrelevant to it).  Depth target Z_gt = d_min / max(d_gt, d_min), d_min = 1.0.
* Data: fresh synthetic scenes every step (tools/synth/synth.py), scene k of step s drawn from
  numpy default_rng([seed, s]) so a resumed run sees the same data; held-out set: fixed seed
  12345 (make_fixed_set), never used for training.

Run sizing: `--steps N`, or `--time-budget SEC`: the first `--calib-steps` steps run at
OneCycle's initial lr (max_lr / 25), their wall time sets the number of remaining steps that fit
in the budget, then OneCycleLR starts over those steps (warm-up 30 %, linear anneal).  The
resulting total is stored in the checkpoint, a resumed run keeps it.

Checkpoints (in --out): ckpt_last.pt every --ckpt-every steps, on SIGTERM/SIGINT and at the end
(model float32 state_dict, optimizer, scheduler, step, RNG states, config, history);
snapshots ckpt_step<N>.pt every --snapshot-every steps.  `--resume` continues from ckpt_last.pt.
Logs: train.log (text), metrics.jsonl (one JSON per eval).

Single-threaded by default (`--threads 1`).  tools/train/fastcpu.py rewrites 1x1 convolutions and
ConvTranspose3d so they run on oneDNN instead of Debian's reference BLAS (exact identity;
`--no-fastcpu` disables it).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tools", "reference"))
sys.path.insert(0, os.path.join(REPO, "tools", "synth"))
sys.path.insert(0, HERE)

import evaluate as E  # noqa: E402
import fastcpu  # noqa: E402
import synth  # noqa: E402
from dvanet_ref import DVANet, normalize_uint8_rgb  # noqa: E402

HELDOUT_SEED = 12345
STOP = {"flag": False, "sig": None}


def _on_signal(sig, frame):
    STOP["flag"] = True
    STOP["sig"] = sig


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description="Train DVANet on synthetic stereo")
    ap.add_argument("--out", default="/work/train_run")
    ap.add_argument("--maxdisp", type=int, default=64)
    ap.add_argument("--crop", default="64x128", help="HxW of the training scenes")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--steps", type=int, default=0, help="total steps (0: use --time-budget)")
    ap.add_argument("--time-budget", type=float, default=7200.0, help="seconds, wall clock")
    ap.add_argument("--calib-steps", type=int, default=20)
    ap.add_argument("--max-lr", type=float, default=1.4e-3)
    ap.add_argument("--weight-decay", type=float, default=1e-4)
    ap.add_argument("--clip", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--ckpt-every", type=int, default=50)
    ap.add_argument("--snapshot-every", type=int, default=250)
    ap.add_argument("--eval-every", type=int, default=250)
    ap.add_argument("--heldout-n", type=int, default=24)
    ap.add_argument("--heldout-crop", default="64x128")
    ap.add_argument("--no-fastcpu", action="store_true")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/ckpt_last.pt")
    ap.add_argument("--init-from", default="",
                    help="start a new run (fresh optimizer and OneCycle schedule) from the model "
                         "weights of this checkpoint (a later training stage); ignored on --resume. "
                         "A .safetensors file (e.g. models/dvanet_synth.safetensors) works too; "
                         "its earlier stages then come from --init-chain")
    ap.add_argument("--init-chain", default="",
                    help="JSON file describing the stages that produced a .safetensors "
                         "--init-from (oldest first; see tools/train/stages_1_2.json)")
    ap.add_argument("--amp", choices=["off", "bf16"], default="off",
                    help="bf16: forward/backward under torch.autocast('cpu', bfloat16); weights, "
                         "optimizer and loss stay float32")
    ap.add_argument("--synth", choices=["v1", "v3"], default="v1",
                    help="scene generator: v1 (stages 1-2) or v3 (stage 3: thin structures, large "
                         "texture-less planes, stronger photometric differences, sensor noise, "
                         "JPEG artefacts)")
    return ap.parse_args(argv)


def init_from_safetensors(path, chain_path):
    """A pseudo-checkpoint {model, state} from an exported .safetensors (F16/F32/I64) and the JSON
    description of the stages that made it (list, oldest first, each {config, step,
    train_time_s, started, finished, history}); the checkpoint chain itself lives outside git."""
    import hashlib
    import finish
    sd = {}
    for k, (dt, a) in finish.read_safetensors(path).items():
        t = torch.from_numpy(np.array(a))
        sd[k] = t.long() if dt == "I64" else t.float()
    node = None
    if chain_path:
        with open(chain_path) as f:
            for st in json.load(f):
                st = dict(st)
                st["init_from"] = node
                node = st
    if node is None:
        node = {"step": 0, "train_time_s": 0.0, "config": {}, "history": [], "init_from": None}
    node = dict(node)
    node["path"] = os.path.abspath(path)
    node["sha256"] = hashlib.sha256(open(path, "rb").read()).hexdigest()
    return {"model": sd, "state": node}


def hw(s):
    h, w = s.lower().split("x")
    return int(h), int(w)


class Logger:
    def __init__(self, path):
        self.f = open(path, "a", buffering=1)

    def __call__(self, msg):
        line = time.strftime("%Y-%m-%d %H:%M:%S ") + msg
        print(line, flush=True)
        self.f.write(line + "\n")


def make_batch(gen, seed, step, B, H, W):
    rng = np.random.default_rng([seed, step])
    ss = [gen.sample(rng, H, W) for _ in range(B)]
    L = torch.cat([normalize_uint8_rgb(s["left"]) for s in ss])
    R = torch.cat([normalize_uint8_rgb(s["right"]) for s in ss])
    D = torch.from_numpy(np.stack([s["disp"] for s in ss]))
    Z = torch.from_numpy(np.stack([s["depth"] for s in ss]))
    return L, R, D, Z


def compute_loss(out, D, Z, maxdisp):
    prior, disp, depth = out
    valid = (D > 0) & (D < maxdisp)
    l0 = F.smooth_l1_loss(prior[valid], D[valid])
    l1 = F.smooth_l1_loss(disp[valid], D[valid])
    lz = F.smooth_l1_loss(depth[valid], Z[valid])
    total = l0 / l0.detach() + l1 / l1.detach() + lz / lz.detach()
    epe = (disp.detach()[valid] - D[valid]).abs().mean()
    return total, {"l_prior": float(l0), "l_disp": float(l1), "l_depth": float(lz),
                   "epe": float(epe)}


def make_scheduler(opt, total, max_lr):
    return torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=max_lr, total_steps=total,
                                               anneal_strategy="linear")


def save_ckpt(path, model, opt, sched, state):
    tmp = path + ".tmp"
    torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict() if sched is not None else None,
                "state": state,
                "rng": {"torch": torch.get_rng_state(), "python": random.getstate(),
                        "numpy": np.random.get_state()}}, tmp)
    os.replace(tmp, path)


def run_eval(model, heldout, moto, maxdisp, log):
    t0 = time.time()
    h, _ = E.eval_heldout(model, heldout, maxdisp)
    m, _ = E.eval_motorcycle(model, maxdisp, moto)
    dt = time.time() - t0
    log(f"eval heldout all EPE {h['all']['epe']:.3f} bad2 {h['all']['bad2']:.2f}% | noc EPE "
        f"{h['noc']['epe']:.3f} | motorcycle EPE {m['epe']:.3f} bad2 {m['bad2']:.2f}% bad4 "
        f"{m['bad4']:.2f}% ({dt:.0f} s)")
    return {"heldout": h, "motorcycle": m, "eval_s": dt}


def main(argv=None):
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    os.makedirs(args.out, exist_ok=True)
    log = Logger(os.path.join(args.out, "train.log"))
    ckpt_path = os.path.join(args.out, "ckpt_last.pt")
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)

    H, W = hw(args.crop)
    torch.manual_seed(args.seed)
    random.seed(args.seed)
    np.random.seed(args.seed)
    model = DVANet(args.maxdisp)
    if not args.no_fastcpu:
        log(f"fastcpu patch: {fastcpu.patch_model(model)}")
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=args.max_lr / 25.0,
                            weight_decay=args.weight_decay)
    sched = None
    state = {"step": 0, "total_steps": args.steps or None, "calib_steps": 0,
             "train_time_s": 0.0, "history": [], "config": vars(args),
             "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    if args.init_from and not (args.resume and os.path.exists(ckpt_path)):
        if args.init_from.endswith(".safetensors"):
            ck = init_from_safetensors(args.init_from, args.init_chain)
        else:
            ck = torch.load(args.init_from, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        ps = ck["state"]
        state["init_from"] = {"path": os.path.abspath(args.init_from), "step": ps["step"],
                              "total_steps": ps.get("total_steps"),
                              "train_time_s": ps["train_time_s"], "config": ps["config"],
                              "started": ps.get("started"), "finished": ps.get("finished"),
                              "history": ps.get("history", []),
                              "init_from": ps.get("init_from")}
        log(f"initialised from {args.init_from} (its step {ps['step']}, "
            f"{ps['train_time_s'] / 3600:.2f} h): new optimizer and schedule")
    if args.resume and os.path.exists(ckpt_path):
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        state = ck["state"]
        if state["total_steps"]:
            sched = make_scheduler(opt, state["total_steps"] - state["calib_steps"],
                                   state["config"]["max_lr"])
            if ck["scheduler"] is not None:
                sched.load_state_dict(ck["scheduler"])
            opt.load_state_dict(ck["optimizer"])  # creating the scheduler reset the lr
        torch.set_rng_state(ck["rng"]["torch"])
        random.setstate(ck["rng"]["python"])
        np.random.set_state(ck["rng"]["numpy"])
        # the data/config of the original run win over the command line (except bookkeeping)
        for k in ("maxdisp", "crop", "batch", "seed", "max_lr", "weight_decay", "clip",
                  "heldout_n", "heldout_crop", "time_budget", "calib_steps", "steps", "amp",
                  "synth", "threads", "no_fastcpu", "eval_every", "snapshot_every"):
            if k in state["config"]:
                setattr(args, k, state["config"][k])
        H, W = hw(args.crop)
        torch.set_num_threads(args.threads)
        log(f"resumed from {ckpt_path} at step {state['step']} / {state['total_steps']}")
    elif args.resume:
        log(f"--resume given but {ckpt_path} does not exist: starting fresh")
    log(f"config: {json.dumps(vars(args))}")
    log(f"torch {torch.__version__}, threads {torch.get_num_threads()}")

    gen = synth.SceneGenerator(args.maxdisp, variant=args.synth)
    log(f"textures: {gen.bank.source}")
    hh, hw_ = hw(args.heldout_crop)
    # the held-out set always comes from the v1 generator (comparable across stages)
    heldout = synth.make_fixed_set(args.heldout_n, hh, hw_, args.maxdisp, seed=HELDOUT_SEED,
                                   gen=synth.SceneGenerator(args.maxdisp))
    moto = E.load_motorcycle()

    step = state["step"]
    t_run0 = time.time()
    time_at_resume = state["train_time_s"]
    acc = []
    t_step_mark = time.time()
    while True:
        if state["total_steps"] is not None and step >= state["total_steps"]:
            break
        if STOP["flag"]:
            break
        t0 = time.time()
        # calibration (time-budget mode): fixed lr = max_lr / 25 until the schedule is sized
        if state["total_steps"] is None and step == args.calib_steps:
            elapsed = state["train_time_s"]
            per = elapsed / max(1, step)
            evals_overhead = 1.08  # eval + checkpoint time, measured ~5-8 %
            remaining = int((args.time_budget - elapsed) / (per * evals_overhead))
            remaining = max(remaining, 50)
            state["calib_steps"] = step
            state["total_steps"] = step + remaining
            log(f"calibration: {per:.2f} s/step over {step} steps -> total_steps "
                f"{state['total_steps']} ({remaining} scheduled) for a {args.time_budget:.0f} s "
                f"budget")
        if sched is None and state["total_steps"] is not None:
            sched = make_scheduler(opt, state["total_steps"] - state["calib_steps"], args.max_lr)

        L, R, D, Z = make_batch(gen, args.seed, step, args.batch, H, W)
        if args.amp == "bf16":
            with torch.autocast("cpu", dtype=torch.bfloat16):
                out = model(L, R)
            out = tuple(o.float() for o in out)
        else:
            out = model(L, R)
        loss, parts = compute_loss(out, D, Z, args.maxdisp)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), args.clip)
        opt.step()
        lr = opt.param_groups[0]["lr"]
        if sched is not None:
            sched.step()
        step += 1
        dt = time.time() - t0
        state["train_time_s"] += dt
        parts["gnorm"] = float(gnorm)
        parts["step_s"] = dt
        acc.append(parts)

        if step % args.log_every == 0 or step == 1:
            n = len(acc)
            mean = {k: sum(a[k] for a in acc) / n for k in acc[0]}
            wall = (time.time() - t_step_mark) / n
            t_step_mark = time.time()
            tot = state["total_steps"]
            eta = ""
            if tot:
                eta_s = (tot - step) * mean["step_s"] * 1.06  # + eval/checkpoint overhead
                eta = f" eta {eta_s / 60:.0f} min ({time.strftime('%H:%M', time.localtime(time.time() + eta_s))})"
            log(f"step {step}/{tot or '?'} lr {lr:.2e} loss D0 {mean['l_prior']:.3f} D1 "
                f"{mean['l_disp']:.3f} Z {mean['l_depth']:.4f} EPE {mean['epe']:.3f} gnorm "
                f"{mean['gnorm']:.2f} | {mean['step_s']:.2f} s/step ({wall:.2f} incl. eval){eta}")
            state["history"].append({"step": step, "lr": lr, **mean, "s_per_step": wall})
            acc = []

        final = state["total_steps"] is not None and step >= state["total_steps"]
        if step % args.eval_every == 0 or final:
            state["eval_last"] = run_eval(model, heldout, moto, args.maxdisp, log)
            state["eval_last"]["step"] = step
            with open(os.path.join(args.out, "metrics.jsonl"), "a") as f:
                f.write(json.dumps(state["eval_last"]) + "\n")
        if step % args.ckpt_every == 0 or final or STOP["flag"]:
            state["step"] = step
            save_ckpt(ckpt_path, model, opt, sched, state)
        if step % args.snapshot_every == 0:
            state["step"] = step
            save_ckpt(os.path.join(args.out, f"ckpt_step{step:06d}.pt"), model, opt, sched,
                      state)

    state["step"] = step
    save_ckpt(ckpt_path, model, opt, sched, state)
    if STOP["flag"]:
        log(f"stopped by signal {STOP['sig']} at step {step}; checkpoint saved, resume with "
            f"--resume")
        return 0
    state["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    save_ckpt(ckpt_path, model, opt, sched, state)
    with open(os.path.join(args.out, "DONE"), "w") as f:
        f.write(f"finished step {step} at {state['finished']}\n")
    log(f"finished: {step} steps, train time {state['train_time_s'] / 3600:.2f} h "
        f"(this process {(time.time() - t_run0) / 3600:.2f} h, earlier {time_at_resume / 3600:.2f} h)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
