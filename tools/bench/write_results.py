#!/usr/bin/env python3
"""Report of bench/run_bench.sh: reads its raw outputs ($OUT) and writes a new section at the top of
bench/RESULTS_ARCHIVE.md (the dated runs; bench/RESULTS.md is the hand-kept summary) and the peer table of README.md (between `<!-- peer-table:begin -->` and
`<!-- peer-table:end -->`).

  python write_results.py --out OUT --command CMD --elapsed S --runs R --threads T [--note N] \
      --results bench/RESULTS_ARCHIVE.md [--readme README.md]
  python write_results.py --accuracy DISP.pfm FIXTURE_DIR     -> {"acc_mean_px": .., "acc_max_px": ..}

Files read from OUT (each optional except dvanet.json): dvanet.json, profile.json, peers.jsonl,
dvanet_acc.json, sgemm.json, exports.jsonl, clblast.txt, tune.txt, start.json,
dvanet_{default,direct,f4}.json, dvanet_{intel,intel_direct}.json (Intel's runtime rows).
"""
import argparse
import datetime
import json
import os
import subprocess
import sys

import numpy as np


def read_pfm(path):
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind not in (b"Pf", b"PF"):
            raise SystemExit(f"write_results.py: {path}: not a PFM file")
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        a = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4")
    ch = 1 if kind == b"Pf" else 3
    return a.reshape(h, w, ch)[::-1, :, 0].astype(np.float64)


def accuracy(pfm, fixture):
    ref = np.load(os.path.join(fixture, "disparity_fp64.npy")).astype(np.float64)
    got = read_pfm(pfm)
    ref = ref.reshape(got.shape)
    err = np.abs(got - ref)
    print(json.dumps({"acc_fixture": fixture, "acc_mean_px": float(err.mean()), "acc_max_px": float(err.max())}))


def load(out, name):
    p = os.path.join(out, name)
    if not os.path.exists(p) or os.path.getsize(p) == 0:
        return None
    if name.endswith(".jsonl"):
        return [json.loads(l) for l in open(p) if l.strip().startswith("{")]
    if name.endswith(".json"):
        try:
            return json.load(open(p))
        except ValueError:
            return None
    return open(p).read()


def cpu_name():
    """The CPU kind (tools/bench/cpu_kind.py): model name, family / model, the flags that matter."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import cpu_kind
    return cpu_kind.describe(cpu_kind.this_machine())


def size_key(d):
    return f"{d['height']}x{d['width']}:{d['maxdisp']}"


def fmt_ms(ms):
    return f"{ms / 1000:.2f} s" if ms >= 1000 else f"{ms:.0f} ms"


def fmt_px(v):
    return "–" if v is None else f"{v:.2g}" if v < 0.01 else f"{v:.3g}"


PEER_NAMES = {"openvino-f32": "OpenVINO CPU, f32 (INFERENCE_PRECISION_HINT=f32)",
              "openvino": "OpenVINO CPU, default precision", "onnxruntime": "ONNX Runtime CPU",
              "torch-pypi": "PyTorch (PyPI)", "torch-debian": "PyTorch (Debian python3-torch)"}


EXTRA_RUNS = (("intel", "**dvanet-cl**, Intel's OpenCL CPU runtime", ""),
              ("intel_direct", "dvanet-cl, Intel's runtime, direct 3D path (DVANET_CONV3D=direct)", ""))


def extra_runs(out):
    """dvanet_bench runs on other devices / paths (run_bench.sh's `intel` extra): [(label, json)]."""
    return [(label, d) for name, label, _ in EXTRA_RUNS if (d := load(out, f"dvanet_{name}.json"))]


def peer_table(dv, peers, acc, sizes, short=False, extra=()):
    """Markdown rows: dvanet-cl first (then its runs on other devices), then every peer in PEERS order
    (failed ones say why)."""
    base = {size_key(d): d["median_ms"] for d in dv["sizes"]}
    head = "| peer | version / precision | " + " | ".join(f"{s.replace(':', ' / ')}" for s in sizes) + \
           " | vs float64 (fixture): mean / max px |"
    lines = [head, "|" + "---|" * (3 + len(sizes))]
    cell = [f"{fmt_ms(base[s])} (1.00)" if s in base else "–" for s in sizes]
    a = f"{fmt_px(acc.get('acc_mean_px'))} / {fmt_px(acc.get('acc_max_px'))}" if acc else "–"
    lines.append(f"| **dvanet-cl** | {dv['device']} | " + " | ".join(cell) + f" | {a} |")
    for label, d in extra:
        t = {size_key(x): x["median_ms"] for x in d["sizes"]}
        cells = [f"{fmt_ms(t[s])} ({t[s] / base[s]:.2f})" if s in t and s in base else "–" for s in sizes]
        lines.append(f"| {label} | {d['device']} | " + " | ".join(cells) + " | – |")
    order = []
    for r in peers:
        if r["peer"] not in order:
            order.append(r["peer"])
    for p in order:
        rows = {r["size"]: r for r in peers if r["peer"] == p}
        ver = next((f"{r.get('version', '')}, {r.get('precision', '')}"
                    for r in rows.values() if "version" in r), "")
        cells, accs = [], "–"
        for s in sizes:
            r = rows.get(s)
            if r is None:
                cells.append("–")
            elif "error" in r or "median_ms" not in r:
                cells.append("failed: " + r.get("error", "no time")[:120].replace("|", "/"))
            else:
                ratio = r["median_ms"] / base[s] if s in base else float("nan")
                cells.append(f"{fmt_ms(r['median_ms'])} ({ratio:.2f})")
            if r is not None and "acc_mean_px" in r:
                accs = f"{fmt_px(r['acc_mean_px'])} / {fmt_px(r['acc_max_px'])}"
        lines.append(f"| {PEER_NAMES.get(p, p)} | {ver} | " + " | ".join(cells) + f" | {accs} |")
    return lines


def versus_lines(dv, extra, peers, sizes, ref="openvino-f32"):
    """One line: every dvanet-cl run's time over the reference peer's (below 1 = dvanet-cl is faster)."""
    rt = {r["size"]: r["median_ms"] for r in peers if r["peer"] == ref and "median_ms" in r}
    if not rt:
        return []
    parts = []
    for label, d in [("dvanet-cl, " + dv["device"], dv)] + list(extra):
        t = {size_key(x): x["median_ms"] for x in d["sizes"]}
        cells = [f"{s.replace(':', '/')} {t[s] / rt[s]:.2f}" for s in sizes if s in t and s in rt]
        if cells:
            parts.append(f"{label.replace('**', '')}: " + ", ".join(cells))
    return [f"Time over {PEER_NAMES.get(ref, ref)}'s time (below 1 = dvanet-cl is faster; the issue-17 target "
            "is 0.83 (1 / 1.2) or less on PoCL and below 1 on Intel's runtime; issue 21's: 1.15 or less for Intel's "
            "runtime with the direct 3D path): " + "; ".join(parts) + ".", ""]


def roofline_lines(prof, first_only_layers=True):
    lines = []
    for i, s in enumerate(prof["sizes"]):
        rf = s.get("roofline")
        if not rf:
            continue
        lines.append(f"Roofline per layer class at {s['height']}x{s['width']}/{s['maxdisp']} (profiled run, kernel "
                     f"times; SGEMM ceiling {rf['ceiling_gflops']:.1f} GFLOP/s; `%` = GEMM rate for Winograd, "
                     "nominal rate for the rest):")
        lines.append("")
        hdr = "| {} | layers | ms | GFLOP (nominal) | GFLOP (GEMM) | MiB read | MiB written | GFLOP/s | GEMM GFLOP/s | % of SGEMM |"
        lines += [hdr.format("class"), "|---|---|---|---|---|---|---|---|---|---|"]

        def row(r, name):
            return (f"| {name} | {r['layers']} | {r['ms']:.1f} | {r['flops'] * 1e-9:.2f} | {r['gemm_flops'] * 1e-9:.2f} | "
                    f"{r['bytes_read'] / 2**20:.1f} | {r['bytes_written'] / 2**20:.1f} | {r['gflops']:.1f} | "
                    f"{r['gemm_gflops']:.1f} | {r['pct_ceiling']:.0f} % |")
        for g in rf["groups"]:
            lines.append(row(g, g["name"]))
        lines.append(row(rf["total"], "**total**"))
        lines.append("")
        if i == 0 or not first_only_layers:
            lines.append(f"<details><summary>Per layer at {s['height']}x{s['width']}/{s['maxdisp']} ({len(rf['layers'])} layers, slowest first)</summary>")
            lines.append("")
            lines += [hdr.format("layer (class)"), "|---|---|---|---|---|---|---|---|---|---|"]
            for r in rf["layers"]:
                lines.append(row(r, f"{r['name']} ({r['kind']})"))
            lines.append("")
            lines.append("</details>")
            lines.append("")
    return lines


def write_atomic(path, text):
    tmp = path + ".part"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def replace_between(text, begin, end, body):
    i, j = text.find(begin), text.find(end)
    if i < 0 or j < i:
        return None
    return text[:i + len(begin)] + "\n" + body.rstrip() + "\n" + text[j:]


def report(a):
    out = a.out
    dv = load(out, "dvanet.json")
    if not dv:
        raise SystemExit(f"write_results.py: {out}/dvanet.json missing: dvanet_bench did not run")
    peers = load(out, "peers.jsonl") or []
    acc = load(out, "dvanet_acc.json") or {}
    sg = load(out, "sgemm.json")
    prof = load(out, "profile.json")
    exports = load(out, "exports.jsonl") or []
    sizes = [size_key(d) for d in dv["sizes"]]
    cpu = cpu_name()
    today = datetime.datetime.utcnow().strftime("%Y-%m-%d %H:%M UTC")
    L = [f"## {today} — {cpu} (lscpu), {os.cpu_count()} cores: dvanet-cl and its peers",
         "",
         f"Command: `{a.command}` (took {a.elapsed / 60:.1f} min). OpenCL device: {dv['device']}. Every peer: "
         f"{a.threads} threads, the same inputs (the bundled pair resized to each size), median of {a.runs} runs "
         "after one warm-up. Cells: time per pair (peer / dvanet-cl; above 1 = dvanet-cl is faster). Accuracy: "
         "each runtime at the fixture's size on the fixture's own inputs against its float64 disparity "
         f"({acc.get('acc_fixture') or next((r['acc_fixture'] for r in peers if 'acc_fixture' in r), 'tests/data/e2e/official')})."]
    if a.note or a.load:
        L += ["", "Conditions: " + (f"load average (1 / 5 / 15 min) at the start / the end {a.load}. " if a.load else "")
              + a.note]
    L.append("")
    extra = extra_runs(out)
    L += peer_table(dv, peers, acc, sizes, extra=extra)
    L.append("")
    L += versus_lines(dv, extra, peers, sizes)
    if sg:
        blas = sg.get("blas") or [{}]
        arch = ", ".join(f"{b.get('internal_api')} {b.get('version')} {b.get('architecture')}" for b in blas if b) or "?"
        rm = ", ".join(sg.get("removed_env") or []) or "none set"
        L.append(f"OpenBLAS SGEMM ceiling: **{sg['gflops']:.1f} GFLOP/s** (numpy {sg['numpy']}, {sg['n']}^3, "
                 f"{sg.get('threads', '?')} threads; kernel: {arch}; OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE removed for "
                 f"that command: {rm}).")
        L.append("")
    for d in dv["sizes"]:
        gf = 2 * d["gmac"] / (d["median_ms"] * 1e-3)
        pct = f", {100 * gf / sg['gflops']:.0f} % of SGEMM" if sg else ""
        L.append(f"- dvanet-cl {d['height']}x{d['width']}/{d['maxdisp']}: {d['median_ms']:.0f} ms, {d['gmac']:.1f} GMAC "
                 f"nominal = {gf:.1f} GFLOP/s{pct}; peak device memory {d['peak_bytes'] / 2**20:.0f} MiB; stages "
                 + ", ".join(f"{k} {v:.0f} ms" for k, v in d["stages"].items()))
    for e in exports:
        chk = (f"ONNX Runtime vs the reference's own float32 answer: mean {e['check_mean_px']:.2g} / max "
               f"{e['check_max_px']:.2g} px") if "check_mean_px" in e else "not checked (no ONNX Runtime)"
        L.append(f"- ONNX export {e['height']}x{e['width']}/{e['maxdisp']} (torch {e['torch']}, opset {e['opset']}): {chk}")
    L.append("")
    if prof:
        L += roofline_lines(prof)
    var = {k: load(out, f"dvanet_{k}.json") for k in ("default", "direct", "f4")}
    if all(var.values()):
        d0 = dv["sizes"][0]
        vs = {k: v["sizes"][0]["median_ms"] for k, v in var.items()}
        L.append(f"At {d0['height']}x{d0['width']}/{d0['maxdisp']}: built-in defaults (DVANET_TUNING=off) "
                 f"{vs['default']:.0f} ms, direct conv3d (DVANET_CONV3D=direct) {vs['direct']:.0f} ms, Winograd F(4) "
                 f"(DVANET_WINOGRAD_M=4) {vs['f4']:.0f} ms (medians of 3), against {d0['median_ms']:.0f} ms.")
        L.append("")
    st = load(out, "start.json")
    if st:
        L.append(f"Start-up (launch to the end of a 64x64 pair, maxdisp 64): cold {st['cold']:.2f} s, warm "
                 f"{st['warm']:.2f} s, again {st['warm2']:.2f} s.")
        L.append("")
    for name, title in (("tune.txt", "Autotuner (`dvanet_tune --runs 3`) choices:"), ("clblast.txt", "CLBlast SGEMM on the same device:")):
        t = load(out, name)
        if t:
            L += [title, "", "```"] + [l.rstrip() for l in t.splitlines()] + ["```", ""]
    section = "\n".join(L).rstrip() + "\n"

    old = open(a.results).read() if os.path.exists(a.results) else "# Benchmark results\n\nNewest first.\n"
    head, sep, rest = old.partition("\n## ")
    write_atomic(a.results, head.rstrip() + "\n\n" + section + ("\n## " + rest if sep else ""))
    print(section)
    if a.readme:
        body = [f"Measured by `bench/run_bench.sh` on {today[:10]}, {cpu} ({os.cpu_count()} cores), {a.threads} threads "
                f"for every peer, median of {a.runs} runs (per pair; in brackets peer / dvanet-cl); accuracy against "
                "the float64 answer of the official fixture." + (f" {a.note}" if a.note else ""), ""]
        body += peer_table(dv, peers, acc, sizes, short=True, extra=extra)
        text = open(a.readme).read()
        new = replace_between(text, "<!-- peer-table:begin -->", "<!-- peer-table:end -->", "\n".join(body))
        if new is None:
            print(f"write_results.py: {a.readme} has no peer-table markers; not updated", file=sys.stderr)
        else:
            write_atomic(a.readme, new)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--accuracy", nargs=2, metavar=("PFM", "FIXTURE"))
    ap.add_argument("--out")
    ap.add_argument("--command", default="bench/run_bench.sh")
    ap.add_argument("--elapsed", type=float, default=0)
    ap.add_argument("--runs", default="?")
    ap.add_argument("--threads", default="?")
    ap.add_argument("--note", default="")
    ap.add_argument("--load", default="", help="load averages (1/5/15 min) at the start / the end")
    ap.add_argument("--results", default="bench/RESULTS_ARCHIVE.md")
    ap.add_argument("--readme", default="")
    a = ap.parse_args()
    if a.accuracy:
        return accuracy(*a.accuracy)
    if not a.out:
        raise SystemExit("write_results.py: --out or --accuracy is needed")
    report(a)


if __name__ == "__main__":
    main()
