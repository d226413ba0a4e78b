#!/usr/bin/env python3
"""The CPU kind every benchmark figure is written down with (issue 32: a target met on one CPU kind is
not met on another): lscpu's model name, family and model, and the instruction-set flags that decide
the kernels' speed (avx2, avx512f, avx512_bf16, amx), e.g.

    AMD EPYC (family 26 model 2; avx2 avx512f avx512_bf16; no amx)

Usage: cpu_kind.py            print this machine's line
       cpu_kind.py --json     the same as a JSON object (model_name, family, model, flags)
       cpu_kind.py --selftest check the parser on fixed lscpu texts (exit 0 = pass)
Used by bench/run_bench.sh, bench/alternate.sh and tools/bench/write_results.py."""
import json
import subprocess
import sys

FLAGS = ("avx2", "avx512f", "avx512_bf16")
AMX = ("amx_tile", "amx_bf16", "amx_int8")


def parse_lscpu(text):
    """{'model_name', 'family', 'model', 'flags'} from lscpu's output (missing fields: '?', [])."""
    f = {}
    for line in text.splitlines():
        if ":" in line:
            k, v = line.split(":", 1)
            f.setdefault(k.strip(), v.strip())
    have = set(f.get("Flags", "").split())
    flags = [x for x in FLAGS if x in have]
    if have & set(AMX):
        flags.append("amx")
    return {"model_name": f.get("Model name", "unknown CPU"), "family": f.get("CPU family", "?"),
            "model": f.get("Model", "?"), "flags": flags}


def describe(k):
    isa = " ".join(x for x in k["flags"] if x != "amx") or "no avx2"
    amx = "amx" if "amx" in k["flags"] else "no amx"
    return f"{k['model_name']} (family {k['family']} model {k['model']}; {isa}; {amx})"


def this_machine():
    try:
        out = subprocess.run(["lscpu"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env={"LC_ALL": "C", "PATH": "/usr/bin:/bin"}).stdout
    except OSError:
        out = ""
    return parse_lscpu(out)


def selftest():
    zen4 = ("Architecture: x86_64\nModel name:  AMD EPYC\nCPU family:  26\nModel:  2\n"
            "Flags: fpu sse avx2 avx512f avx512dq avx512_bf16 avx512_vnni\n")
    zen = "Model name: AMD EPYC 7B12\nCPU family: 23\nModel: 49\nFlags: fpu avx avx2 fma\n"
    spr = ("Model name: Intel(R) Xeon(R) Platinum 8481C\nCPU family: 6\nModel: 143\n"
           "Flags: avx2 avx512f avx512_bf16 amx_bf16 amx_tile amx_int8\n")
    cases = [(zen4, "AMD EPYC (family 26 model 2; avx2 avx512f avx512_bf16; no amx)"),
             (zen, "AMD EPYC 7B12 (family 23 model 49; avx2; no amx)"),
             (spr, "Intel(R) Xeon(R) Platinum 8481C (family 6 model 143; avx2 avx512f avx512_bf16; amx)"),
             ("", "unknown CPU (family ? model ?; no avx2; no amx)")]
    bad = 0
    for text, want in cases:
        got = describe(parse_lscpu(text))
        if got != want:
            print(f"cpu_kind selftest: got {got!r}, want {want!r}")
            bad += 1
    # The machine's own line must at least parse.
    print("cpu_kind selftest:", "OK" if not bad else f"{bad} failure(s)", "-", describe(this_machine()))
    return 1 if bad else 0


if __name__ == "__main__":
    if "--selftest" in sys.argv:
        sys.exit(selftest())
    k = this_machine()
    print(json.dumps(k) if "--json" in sys.argv else describe(k))
