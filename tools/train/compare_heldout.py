"""Held-out comparison of committed training states (issue 33): stage 13 (tools/train/state/),
stage 16 (tools/train/state/stage16_from13/) and the average of their weights, on a larger held-out
set than train.py's (64 scenes of the v1 generator at 128x256, maxdisp 192, seed 12345 as train.py's
HELDOUT_SEED). Run: DVANET_SYNTH_PHOTOS=... /work/torchenv/bin/python tools/train/compare_heldout.py
(about 2.5 min per model on 2 loaded cores). Prints EPE over all and non-occluded pixels per model."""
import os, sys, time, numpy as np, torch
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
for p in ("tools/reference", "tools/synth", "tools/train"): sys.path.insert(0, os.path.join(REPO, p))
import evaluate as E, synth, finish
from dvanet_ref import DVANet
torch.set_num_threads(2)
def load(path):
    sd = {}
    for k, (dt, a) in finish.read_safetensors(path).items():
        t = torch.from_numpy(np.array(a)); sd[k] = t.long() if dt == "I64" else t.float()
    return sd
s13 = load(REPO + "/tools/train/state/dvanet_last_stage.safetensors")
s16 = load(REPO + "/tools/train/state/stage16_from13/dvanet_last_stage.safetensors")
avg = {k: (s13[k] if s13[k].dtype == torch.long else 0.5 * (s13[k] + s16[k])) for k in s13}
held = synth.make_fixed_set(64, 128, 256, 192, seed=12345, gen=synth.SceneGenerator(192))
for name, sd in (("stage13", s13), ("stage16", s16), ("avg13_16", avg)):
    m = DVANet(192); m.load_state_dict(sd, strict=True); m.eval()
    t = time.time()
    with torch.no_grad():
        h, _ = E.eval_heldout(m, held, 192)
    print(name, "heldout64 all EPE %.3f noc EPE %.3f (%.0f s)" % (h["all"]["epe"], h["noc"]["epe"], time.time() - t), flush=True)
