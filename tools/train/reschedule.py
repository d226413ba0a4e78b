#!/usr/bin/python3
"""Change the total length of a running stage's OneCycle schedule (a stopped run: SIGTERM first).

usage: python tools/train/reschedule.py OUT_DIR NEW_TOTAL_STEPS

Rewrites OUT/ckpt_last.pt: state["total_steps"] and the scheduler's phase boundaries
(pct_start kept), so that `train.py --resume --out OUT` continues on the new schedule. The change is
recorded in state["schedule_changes"] (step, old total, new total, time), which finish.py's model
card can cite. Refuses totals at or below the current step.
"""
import os
import sys
import time

import torch


def main():
    out, new_total = sys.argv[1], int(sys.argv[2])
    path = os.path.join(out, "ckpt_last.pt")
    ck = torch.load(path, map_location="cpu", weights_only=False)
    st = ck["state"]
    step, old = st["step"], st["total_steps"]
    if new_total <= step:
        sys.exit(f"new total {new_total} <= current step {step}")
    sched_total = new_total - st["calib_steps"]
    sd = ck["scheduler"]
    if sd is not None:
        pct = (sd["_schedule_phases"][0]["end_step"] + 1) / sd["total_steps"]
        sd["total_steps"] = sched_total
        sd["_schedule_phases"][0]["end_step"] = float(pct * sched_total) - 1
        sd["_schedule_phases"][1]["end_step"] = sched_total - 1
    st["total_steps"] = new_total
    st.setdefault("schedule_changes", []).append(
        {"step": step, "old_total": old, "new_total": new_total,
         "time": time.strftime("%Y-%m-%d %H:%M:%S")})
    torch.save(ck, path + ".tmp")
    os.replace(path + ".tmp", path)
    print(f"{path}: total steps {old} -> {new_total} at step {step}")


if __name__ == "__main__":
    main()
