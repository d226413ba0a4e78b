#!/usr/bin/env python3
"""Compares two `dvanet_bench --profile --json F` files: per layer class (the roofline's groups) the
kernel time and rate of A and B as a markdown table, then the layers whose time changed most.

  python3 tools/bench/compare_profiles.py A.json B.json [--names "before" "after"] [--layers N]

Each file's first size is used. Times are the profile's per-layer medians (ms); rates GFLOP/s over
the layer's useful multiply-adds (as the profile prints them). Standard library only.
"""
import argparse
import json
import sys


def roofline(path):
    with open(path) as f:
        j = json.load(f)

    def find(o):
        if isinstance(o, dict):
            if "roofline" in o:
                return o["roofline"]
            for v in o.values():
                r = find(v)
                if r:
                    return r
        elif isinstance(o, list):
            for v in o:
                r = find(v)
                if r:
                    return r
        return None

    r = find(j)
    if not r or "groups" not in r or "layers" not in r:
        sys.exit(f"compare_profiles.py: {path} holds no roofline (run dvanet_bench with --profile --json)")
    return r


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--names", nargs=2, default=["A", "B"])
    ap.add_argument("--layers", type=int, default=10, help="how many changed layers to list (0: none)")
    args = ap.parse_args()
    ra, rb = roofline(args.a), roofline(args.b)
    ga = {g["name"]: g for g in ra["groups"]}
    gb = {g["name"]: g for g in rb["groups"]}
    na, nb = args.names
    print(f"| layer class | {na}: ms (GFLOP/s) | {nb}: ms (GFLOP/s) | {nb} / {na} |")
    print("|---|---|---|---|")
    order = sorted(set(ga) | set(gb), key=lambda n: -max(ga.get(n, {}).get("ms", 0), gb.get(n, {}).get("ms", 0)))
    for n in order:
        x, y = ga.get(n, {}), gb.get(n, {})
        xm, ym = x.get("ms", 0.0), y.get("ms", 0.0)
        ratio = f"{ym / xm:.2f}" if xm > 0 else "-"
        print(f"| {n} | {xm:.1f} ({x.get('gflops', 0):.1f}) | {ym:.1f} ({y.get('gflops', 0):.1f}) | {ratio} |")
    ta, tb = ra["total"]["ms"], rb["total"]["ms"]
    print(f"| total (per-layer sum) | {ta:.1f} | {tb:.1f} | {tb / ta:.2f} |")
    if args.layers > 0:
        la = {l["name"]: l for l in ra["layers"]}
        lb = {l["name"]: l for l in rb["layers"]}
        d = sorted(((lb[n]["ms"] - la[n]["ms"], n) for n in la if n in lb), key=lambda t: -abs(t[0]))
        print(f"\nlayers whose time changed most ({na} -> {nb}):")
        for dd, n in d[: args.layers]:
            print(f"  {n:<48} {la[n]['ms']:8.1f} -> {lb[n]['ms']:8.1f} ms  {dd:+7.1f}  {lb[n]['kind']}")


if __name__ == "__main__":
    main()
