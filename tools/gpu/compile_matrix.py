#!/usr/bin/python3
"""Compile every program a GPU profile's plan uses with the GPU vendors' compilers, no GPU needed.

Input: program dumps (DVANET_DUMP_PROGRAMS=DIR with DVANET_DEVICE_PROFILE=NAME: DIR/plan.json and
the exact sources; tools/gpu/run_matrix.sh makes them). Each distinct (source, options) is compiled
once per target and every kernel of it is reported:

  target       profile         compiler                                   per kernel
  nvidia-sm90  nvidia-h100     clang-15 (nvptx64, libclc) -> PTX -> ptxas   registers, stack, spill
  nvidia-sm89  nvidia-rtx4090    -arch=sm_90 / sm_89                        bytes, shared memory, occupancy
  amd-gfx90a   amd-mi250       clang-15 amdgcn + libclc (-Rpass-analysis=   VGPRs, AGPRs, scratch, spills,
  amd-gfx1100  amd-rx7900        kernel-resource-usage)                     LDS, waves per SIMD
  intel-dg2    intel-arc-a770  ocloc (Debian's intel-opencl-icd) + disasm   SIMD width, scratch, SLM

A program is compiled for the targets of the profiles whose plan uses it (a program with an H100's
-D options is judged by ptxas, not by AMD's compiler). arm-mali-g710's programs have no offline
compiler here (Arm's is not in Debian or PyPI): they are listed, not compiled.

NVIDIA occupancy is computed here at the work-group the plan launched (the largest of its local
sizes) with the published per-SM limits (65,536 registers, 32 blocks; 2,048 threads and 228 KiB
shared memory on sm_90, 1,536 threads and 100 KiB on sm_89; registers allocated per warp in units of
256); AMD's is the compiler's own figure (waves per SIMD); Intel's the SIMD width the compiler chose
(SIMD8 on DG2 is IGC's answer to register pressure: half the work-items in flight per hardware
thread, so half the latency hiding of SIMD16).

Checks (exit status 1 on a failure, each printed):
  * every program compiles for every target;
  * no kernel spills or uses scratch memory on any target (a stack frame on NVIDIA: private
    arrays placed in local memory), except the kernels in KNOWN_SPILLS (the debt being worked on; each with its reason). A kernel listed
    there that no longer spills is reported, so the list only shrinks;
  * no hot kernel (HOT: the 3D and 2D convolutions, deconvolution, attention, regression) compiles
    at SIMD8 on Intel, except those in KNOWN_SIMD8 (with the reason; shrinks only, as above).

Output: --json FILE (every row), --markdown FILE (the table docs/gpu.md embeds; --docs FILE
replaces the text between its `<!-- compile-matrix:begin -->` and `<!-- compile-matrix:end -->`).
Tools: clang-15 and /usr/lib/clc (Debian clang-15, libclc-15), ocloc (intel-opencl-icd), ptxas
($PTXAS, else found under --ptxas-root; tools/gpu/run_matrix.sh unpacks PyPI's
nvidia-cuda-nvcc-cu12 wheel there). A missing tool fails the run, naming it, unless --targets
leaves its targets out.
"""
import argparse
import concurrent.futures
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

TARGETS = ["nvidia-sm90", "nvidia-sm89", "amd-gfx90a", "amd-gfx1100", "intel-dg2"]
PROFILE_TARGETS = {"nvidia-h100": ["nvidia-sm90"], "nvidia-rtx4090": ["nvidia-sm89"], "amd-mi250": ["amd-gfx90a"],
                   "amd-rx7900": ["amd-gfx1100"], "intel-arc-a770": ["intel-dg2"], "arm-mali-g710": []}
CLC = "/usr/lib/clc"
# Known spills: (kernel, target prefix) -> reason. Shrinks only (a listed kernel that compiles
# clean is reported as a failure until it is removed from here).
KNOWN_SPILLS = {
    ("conv3d_wino", "nvidia"): "whole-block Winograd: same register block",
    ("conv3d_wino", "amd"): "whole-block Winograd: same register block",
    ("conv3d_wino", "intel"): "whole-block Winograd: same register block",
}
# The kernels that carry the network's work: a SIMD8 compile of one of these on Intel fails the run.
HOT = {"conv3d", "conv3d_head", "conv3d_wino", "conv3d_wino_chunked", "deconv3d", "attn_window",
       "disparity_regression", "conv2d_dense", "conv2d_pointwise", "conv2d_depthwise"}
# Known SIMD8 compiles of hot kernels on Intel: kernel -> reason. Shrinks only.
KNOWN_SIMD8 = {
    "conv3d": "interleaved direct kernel: COB x XB accumulators in an array; at SIMD16 IGC keeps it in private memory",
    "deconv3d": "the same accumulator array (COB x XB)",
    "conv2d_dense": "COUT_T x XV accumulators in an array, as above",
}
# Intel's old patch-token binaries (ocloc disasm PTM.txt): token numbers and field positions.
TOK_ALLOCATE_LOCAL_SURFACE = 15      # payload word 1: SLM bytes
TOK_MEDIA_VFE_STATE = 18             # payload word 1: per-thread scratch bytes
TOK_EXECUTION_ENVIRONMENT = 23       # payload word 3: largest compiled SIMD size
TOK_STATELESS_PRIVATE_MEMORY = 38    # payload word 3: private memory bytes per work-item (arrays in memory)


def sh(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def find_ptxas(root):
    if os.environ.get("PTXAS"):
        return os.environ["PTXAS"]
    hits = glob.glob(os.path.join(root, "**", "bin", "ptxas"), recursive=True)
    return hits[0] if hits else shutil.which("ptxas")


def options_list(opts):
    return [o for o in opts.split() if o]


def clang_base(target, mcpu, lib, opts):
    return ["clang-15", "-x", "cl", "-cl-std=CL1.2", "-target", target, f"-march={mcpu}" if "nvptx" in target
            else f"-mcpu={mcpu}", "-O3", "-Xclang", "-finclude-default-header", "-Xclang",
            "-mlink-builtin-bitcode", "-Xclang", os.path.join(CLC, lib), "-Wno-linker-warnings", "-Werror"] + \
        (["-nogpulib"] if "amdgcn" in target else []) + options_list(opts)


def nv_occupancy(regs, smem, threads, sm):
    """Resident warps / 64 on one SM at a work-group of `threads` (CUDA occupancy rules)."""
    if threads <= 0:
        return None
    warps = (threads + 31) // 32
    per_warp = max(1, (regs * 32 + 255) // 256) * 256 if regs else 0
    by_regs = 65536 // (per_warp * warps) if per_warp else 32
    by_threads = (2048 if sm == 90 else 1536) // (warps * 32)
    smem_sm = (228 if sm == 90 else 100) * 1024
    by_smem = smem_sm // (smem + 1024) if smem else 32
    blocks = min(32, by_regs, by_threads, by_smem)
    return round(blocks * warps / 64.0, 3), blocks


def compile_nvidia(src, opts, work, ptxas, sms):
    ptx = os.path.join(work, "k.ptx")
    r = sh(clang_base("nvptx64-unknown-nvidiacl", "sm_80", "nvptx64--nvidiacl.bc", opts) + ["-S", "-o", ptx, src])
    if r.returncode != 0:
        return {f"nvidia-sm{sm}": {"error": r.stderr.strip()[-2000:]} for sm in sms}
    out = {}
    for sm in sms:
        r = sh([ptxas, f"-arch=sm_{sm}", "-v", "--warning-as-error", ptx, "-o", os.devnull])
        key = f"nvidia-sm{sm}"
        if r.returncode != 0:
            out[key] = {"error": (r.stderr + r.stdout).strip()[-2000:]}
            continue
        kernels, cur = {}, None
        for line in (r.stderr + r.stdout).splitlines():
            m = re.search(r"Compiling entry function '(\w+)'", line) or re.search(r"Function properties for (\w+)", line)
            if m:
                cur = kernels.setdefault(m.group(1), {})
                continue
            if cur is None:
                continue
            m = re.search(r"(\d+) bytes stack frame, (\d+) bytes spill stores, (\d+) bytes spill loads", line)
            if m:
                cur.update(stack=int(m.group(1)), spill_stores=int(m.group(2)), spill_loads=int(m.group(3)))
            m = re.search(r"Used (\d+) registers", line)
            if m:
                cur["registers"] = int(m.group(1))
                m2 = re.search(r"(\d+) bytes smem", line)
                cur["smem"] = int(m2.group(1)) if m2 else 0
        out[key] = {"kernels": kernels}
    return out


def compile_amd(src, opts, work, cpu):
    obj = os.path.join(work, f"k_{cpu}.o")
    r = sh(clang_base("amdgcn-amd-amdhsa", cpu, "amdgcn--amdhsa.bc", opts) +
           ["-c", "-o", obj, src, "-Rpass-analysis=kernel-resource-usage"])
    if r.returncode != 0:
        return {"error": r.stderr.strip()[-2000:]}
    kernels, cur = {}, None
    fields = {"VGPRs": "vgprs", "AGPRs": "agprs", "SGPRs": "sgprs", "ScratchSize [bytes/lane]": "scratch",
              "Occupancy [waves/SIMD]": "waves_per_simd", "VGPRs Spill": "vgpr_spill", "SGPRs Spill": "sgpr_spill",
              "LDS Size [bytes/block]": "lds"}
    for line in r.stderr.splitlines():
        m = re.search(r"remark: (?:.*: )?Function Name: (\w+)", line)
        if m:
            cur = kernels.setdefault(m.group(1), {})
            continue
        m = re.search(r"remark: (?:[^:]*:\d+:\d+: )?\s*([A-Za-z][A-Za-z /\[\]]*?): (\d+) \[", line)
        if m and cur is not None and m.group(1).strip() in fields:
            cur[fields[m.group(1).strip()]] = int(m.group(2))
    return {"kernels": kernels}


def compile_intel(src, opts, work, device):
    out_bin = os.path.join(work, f"k_{device}")
    r = sh(["ocloc", "compile", "-q", "-file", src, "-device", device, "-options",
            " ".join(["-cl-std=CL1.2"] + options_list(opts)), "-output_no_suffix", "-output", out_bin])
    if r.returncode != 0 or not os.path.exists(out_bin):
        return {"error": (r.stdout + r.stderr).strip()[-2000:]}
    dis = os.path.join(work, f"dis_{device}")
    os.makedirs(dis, exist_ok=True)
    sh(["ocloc", "disasm", "-file", out_bin, "-device", device, "-dump", dis])
    ptm = os.path.join(dis, "PTM.txt")
    if not os.path.exists(ptm):
        return {"error": "ocloc disasm wrote no PTM.txt"}
    kernels, cur, tok = {}, None, None
    for line in open(ptm):
        m = re.match(r"\s*KernelName (\w+)", line)
        if m:
            cur = kernels.setdefault(m.group(1), {"scratch": 0, "slm": 0, "private": 0})
            continue
        m = re.match(r"\s*4 Token (\d+)", line)
        if m:
            tok = int(m.group(1))
            continue
        m = re.match(r"\s*Hex ([0-9a-f ]+)", line)
        if m and cur is not None and tok is not None:
            b = [int(x, 16) for x in m.group(1).split()]
            words = [b[i] | b[i + 1] << 8 | b[i + 2] << 16 | b[i + 3] << 24 for i in range(0, len(b) - 3, 4)]
            if tok == TOK_EXECUTION_ENVIRONMENT and len(words) > 3:
                cur["simd"] = words[3]
            elif tok == TOK_MEDIA_VFE_STATE and len(words) > 1:
                cur["scratch"] = max(cur["scratch"], words[1])
            elif tok == TOK_STATELESS_PRIVATE_MEMORY and len(words) > 3:
                cur["private"] = max(cur["private"], words[3])
            elif tok == TOK_ALLOCATE_LOCAL_SURFACE and len(words) > 1:
                cur["slm"] += words[1]
            tok = None
    # The kernels of a program appear in one PTM in order; a kernel's own tokens follow its name.
    return {"kernels": kernels}


def spills(target, k):
    if "error" in k:
        return False
    if target.startswith("nvidia"):
        return k.get("spill_stores", 0) > 0 or k.get("stack", 0) > 0
    if target.startswith("amd"):
        return k.get("scratch", 0) > 0 or k.get("vgpr_spill", 0) > 0
    return k.get("scratch", 0) > 0 or k.get("private", 0) > 0


def compile_program(job):
    src, opts, targets, ptxas = job
    work = tempfile.mkdtemp(prefix="dvanet_cm_")
    try:
        res = {}
        sms = [int(t[len("nvidia-sm"):]) for t in targets if t.startswith("nvidia-sm")]
        if sms:
            res.update(compile_nvidia(src, opts, work, ptxas, sms))
        for t in targets:
            if t.startswith("amd-"):
                res[t] = compile_amd(src, opts, work, t[len("amd-"):])
            elif t.startswith("intel-"):
                res[t] = compile_intel(src, opts, work, t[len("intel-"):])
        return res
    finally:
        shutil.rmtree(work, ignore_errors=True)


SELFTEST_CLEAN = "__kernel void k(__global float* a) { a[get_global_id(0)] *= 2.0f; }\n"
# A private array indexed by a runtime value: a stack frame on NVIDIA, scratch on AMD and Intel.
SELFTEST_SPILL = ("__kernel void k(__global float* a, int n) {\n  float t[1024];\n"
                  "  for (int i = 0; i < 1024; ++i) t[i] = a[i * n];\n  a[get_global_id(0)] = t[n & 1023];\n}\n")


def selftest(targets, ptxas):
    """The compilers and this script's readings of them: a plain kernel is clean on every target,
    a kernel with a runtime-indexed private array is reported as spilling on every target."""
    work = tempfile.mkdtemp(prefix="dvanet_cm_selftest_")
    ok = True
    try:
        for name, text, want in (("clean", SELFTEST_CLEAN, False), ("spill", SELFTEST_SPILL, True)):
            src = os.path.join(work, name + ".cl")
            open(src, "w").write(text)
            res = compile_program((src, "", targets, ptxas))
            for t in targets:
                r = res.get(t, {"error": "not compiled"})
                k = r.get("kernels", {}).get("k") if "error" not in r else None
                if k is None:
                    print(f"compile_matrix --selftest: {name} kernel not compiled for {t}: {r.get('error', r)}",
                          file=sys.stderr)
                    ok = False
                elif spills(t, k) != want:
                    print(f"compile_matrix --selftest: {name} kernel on {t}: spills={spills(t, k)}, expected {want}: {k}",
                          file=sys.stderr)
                    ok = False
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("compile_matrix --selftest:", "OK" if ok else "FAILED")
    return ok


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dumps", nargs="*", help="program dump folders (plan.json inside)")
    ap.add_argument("--selftest", action="store_true",
                    help="first check, on two planted kernels, that a clean one passes and a spilling one is caught")
    ap.add_argument("--targets", default=",".join(TARGETS))
    ap.add_argument("--ptxas-root", default="build/gpu-tools")
    ap.add_argument("--json")
    ap.add_argument("--markdown")
    ap.add_argument("--docs")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    targets = [t for t in a.targets.split(",") if t]
    bad = [t for t in targets if t not in TARGETS]
    if bad:
        print(f"compile_matrix: unknown target(s) {bad}; known: {TARGETS}", file=sys.stderr)
        return 2
    need = {"clang-15": any(t.startswith(("nvidia", "amd")) for t in targets),
            "ocloc": any(t.startswith("intel") for t in targets)}
    for tool, needed in need.items():
        if needed and not shutil.which(tool):
            print(f"compile_matrix: {tool} not found (see the docstring: which package installs it)", file=sys.stderr)
            return 1
    ptxas = find_ptxas(a.ptxas_root) if any(t.startswith("nvidia") for t in targets) else None
    if any(t.startswith("nvidia") for t in targets) and not ptxas:
        print(f"compile_matrix: ptxas not found ($PTXAS, under {a.ptxas_root}, or on PATH)", file=sys.stderr)
        return 1
    if a.selftest and not selftest(targets, ptxas):
        return 1
    if not a.dumps:
        return 0
    # distinct (source text, options) over every dump; which profiles, kernels, layers, local sizes use it
    progs = {}
    for d in a.dumps:
        plan = json.load(open(os.path.join(d, "plan.json")))
        prof = plan.get("profile") or plan.get("device")
        if prof not in PROFILE_TARGETS:
            print(f"compile_matrix: {d}: profile '{prof}' has no target here (known: {sorted(PROFILE_TARGETS)})",
                  file=sys.stderr)
            return 2
        for p in plan["programs"]:
            path = os.path.join(d, p["file"])
            text = open(path).read()
            key = (text, p["options"])
            e = progs.setdefault(key, {"program": p["program"], "options": p["options"], "path": path,
                                       "profiles": set(), "kernels": {}})
            e["profiles"].add(f"{prof}/{plan.get('precision', 'fp32')}")
            e.setdefault("targets", set()).update(t for t in PROFILE_TARGETS[prof] if t in targets)
            for k in p["kernels"]:
                ke = e["kernels"].setdefault(k["name"], {"layers": set(), "local": set()})
                ke["layers"].update(k["layers"])
                ke["local"].update(k["local_sizes"])
    jobs = [(e["path"], e["options"], sorted(e["targets"]), ptxas) for e in progs.values()]
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        results = list(ex.map(compile_program, jobs))
    rows, failures, known_hit = [], [], set()
    for e, res in zip(progs.values(), results):
        for kname, ke in sorted(e["kernels"].items()):
            wg = max((eval_wg(s) for s in ke["local"]), default=0)
            row = {"program": e["program"], "options": e["options"], "kernel": kname, "profiles": sorted(e["profiles"]),
                   "layers": len(ke["layers"]), "work_group": wg, "targets": {}}
            for t in sorted(e["targets"]):
                r = res.get(t, {"error": "not compiled"})
                if "error" in r:
                    row["targets"][t] = {"error": r["error"]}
                    failures.append(f"{e['program']} [{e['options']}] does not compile for {t}: {r['error'][-400:]}")
                    continue
                k = dict(r["kernels"].get(kname, {"error": "kernel not in the compiler's report"}))
                if t.startswith("nvidia") and "registers" in k:
                    occ = nv_occupancy(k["registers"], k.get("smem", 0), wg, int(t[len("nvidia-sm"):]))
                    if occ:
                        k["occupancy"], k["blocks_per_sm"] = occ
                row["targets"][t] = k
                if spills(t, k):
                    vendor = t.split("-")[0]
                    if (kname, vendor) in KNOWN_SPILLS:
                        known_hit.add((kname, vendor))
                    else:
                        failures.append(f"{kname} ({e['program']} [{e['options']}]) spills or keeps arrays in memory "
                                        f"(stack / scratch / private) on {t}: {k}")
            rows.append(row)
    simd8_hit = set()
    for r in rows:
        k = r["targets"].get("intel-dg2", {})
        if r["kernel"] in HOT and k.get("simd") == 8:
            if r["kernel"] in KNOWN_SIMD8:
                simd8_hit.add(r["kernel"])
            else:
                failures.append(f"{r['kernel']} ({r['program']} [{r['options']}]) compiles at SIMD8 on intel-dg2 "
                                "(register pressure: a hot kernel must reach SIMD16)")
    if "intel-dg2" in targets:
        for kname, why in KNOWN_SIMD8.items():
            if kname not in simd8_hit and any(r["kernel"] == kname and "intel-dg2" in r["targets"] for r in rows):
                failures.append(f"{kname} no longer compiles at SIMD8 on intel-dg2: remove it from KNOWN_SIMD8 ({why})")
    present = {(r["kernel"], t.split("-")[0]) for r in rows for t, k in r["targets"].items() if "error" not in k}
    for key, why in KNOWN_SPILLS.items():
        if key in present and key not in known_hit and any(t.startswith(key[1]) for t in targets):
            failures.append(f"{key[0]} on {key[1]} no longer spills: remove it from KNOWN_SPILLS ({why})")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"targets": targets, "rows": rows, "known_spills": {f"{k[0]}@{k[1]}": v
                       for k, v in KNOWN_SPILLS.items()}, "known_simd8": KNOWN_SIMD8}, f, indent=1)
    md = markdown(rows, targets)
    if a.markdown:
        open(a.markdown, "w").write(md)
    if a.docs:
        text = open(a.docs).read()
        b, e_ = "<!-- compile-matrix:begin -->", "<!-- compile-matrix:end -->"
        if b not in text or e_ not in text:
            failures.append(f"{a.docs} has no {b} ... {e_} section")
        else:
            text = text[:text.index(b) + len(b)] + "\n" + md + text[text.index(e_):]
            open(a.docs, "w").write(text)
    for f in failures:
        print("compile_matrix: FAIL:", f)
    n_k = len(rows)
    print(f"compile_matrix: {len(progs)} programs, {n_k} kernels, {len(targets)} targets; "
          f"{len(known_hit)} known spill(s) still there; {len(simd8_hit)} known SIMD8 kernel(s); {len(failures)} failure(s)")
    return 1 if failures else 0


def eval_wg(s):
    n = 1
    for x in s.split("x"):
        n *= int(x)
    return n


def cell(t, k):
    if "error" in k:
        return "**error**"
    if t.startswith("nvidia"):
        s = f"{k.get('registers', '?')} r"
        if k.get("spill_stores") or k.get("stack"):
            s += f", **{k.get('spill_stores', 0)} B spill, {k.get('stack', 0)} B stack**"
        if "occupancy" in k:
            s += f", occ {k['occupancy']:.2f}"
        return s
    if t.startswith("amd"):
        s = f"{k.get('vgprs', '?')}+{k.get('agprs', 0)} v"
        if k.get("scratch") or k.get("vgpr_spill"):
            s += f", **{k.get('scratch', 0)} B scratch**"
        if "waves_per_simd" in k:
            s += f", {k['waves_per_simd']} w"
        return s
    s = f"SIMD{k.get('simd', '?')}"
    if k.get("scratch"):
        s += f", **{k['scratch']} B scratch**"
    if k.get("private"):
        s += f", **{k['private']} B private**"
    return s


SHORT = {"nvidia-h100": "H100", "nvidia-rtx4090": "4090", "amd-mi250": "MI250", "amd-rx7900": "7900",
         "intel-arc-a770": "A770", "arm-mali-g710": "Mali"}


def profiles_cell(profiles):
    names = sorted({p.split("/")[0] for p in profiles}, key=list(SHORT).index)
    return "all" if len(names) == len(SHORT) else ", ".join(SHORT[n] for n in names)


def markdown(rows, targets):
    head = "| kernel | options | profiles | WG | " + " | ".join(targets) + " |\n|---|---|---|---|" + "---|" * len(targets) + "\n"
    body = ""
    for r in sorted(rows, key=lambda r: (r["program"], r["kernel"], r["options"])):
        opts = " ".join(o for o in r["options"].split() if not o.startswith("-cl-"))
        body += f"| `{r['kernel']}` | `{opts}` | {profiles_cell(r['profiles'])} | {r['work_group'] or '-'} | " + \
            " | ".join(cell(t, r["targets"][t]) if t in r["targets"] else "·" for t in targets) + " |\n"
    legend = ("\nNVIDIA: registers per work-item (r), spill and stack bytes, occupancy (resident warps / 64 at "
              "the planned work-group). AMD: VGPRs + AGPRs (v), scratch bytes per lane, waves per SIMD "
              "(compiler's figure). Intel: the SIMD width the compiler chose, scratch per thread, private memory per "
              "work-item (arrays the compiler placed in memory). Bold: a "
              "spill or scratch memory. ·: no profile of that target uses the program (Mali's have no compiler here). "
              "Profiles: the GPU profiles whose plan builds the program (all: every one).\n")
    return head + body + legend


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
