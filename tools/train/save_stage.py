#!/usr/bin/env python3
"""Commit-able state of a finished training stage, so that the next machine can continue it:

  tools/train/state/dvanet_last_stage.safetensors   the stage's weights (F16 / F32 / I64 as
                                                     models/dvanet_synth.safetensors, finish.export)
  tools/train/state/stages.json                      every stage so far, oldest first (config,
                                                     steps, times, evaluations, the weights' sha256)

    /work/torchenv/bin/python tools/train/save_stage.py --ckpt /work/train_run5/ckpt_last.pt

The next stage starts from them (tools/train/README.md, "Resume"):
  train.py --init-from tools/train/state/dvanet_last_stage.safetensors \
           --init-chain tools/train/state/stages.json ...
The bundled model (models/dvanet_synth.safetensors) is not touched: switching it is finish.py's
job, with the fixtures and the self-test data regenerated.
"""
import argparse
import json
import os
import sys

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(REPO, "tools", "reference"))
import finish  # noqa: E402


def chain_of(state):
    """The stages of a checkpoint's state, oldest first, each without its init_from link."""
    out, node = [], state
    while node:
        st = {k: v for k, v in node.items() if k not in ("init_from", "path")}
        out.append(st)
        node = node.get("init_from")
    return out[::-1]


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--out", default=os.path.join(HERE, "state"))
    ap.add_argument("--note", default="")
    a = ap.parse_args(argv)
    ck = torch.load(a.ckpt, map_location="cpu", weights_only=False)
    state = ck["state"]
    if state.get("step") != state.get("total_steps"):
        print(f"save_stage: {a.ckpt} is at step {state.get('step')} of {state.get('total_steps')}: "
              f"finish the stage first (train.py --resume)", file=sys.stderr)
        return 1
    os.makedirs(a.out, exist_ok=True)
    weights = os.path.join(a.out, "dvanet_last_stage.safetensors")
    cfg = state.get("config", {})
    meta = {"maxdisp": cfg.get("maxdisp", 192), "note": "training state, not the bundled model"}
    info = finish.export(ck["model"], weights, meta)
    stages = chain_of(state)
    stages[-1]["sha256"] = info["sha256"]
    stages[-1]["eval_last"] = state.get("eval_last")
    if a.note:
        stages[-1]["note"] = a.note
    tmp = os.path.join(a.out, "stages.json.tmp")
    with open(tmp, "w") as f:
        json.dump(stages, f, indent=1, default=str)
    os.replace(tmp, os.path.join(a.out, "stages.json"))
    print(f"save_stage: {len(stages)} stages; {weights} ({info['bytes']} bytes, sha256 {info['sha256'][:16]}..., "
          f"max relative rounding {info['max_rel_rounding']:.2e})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
