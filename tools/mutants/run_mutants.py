#!/usr/bin/env python3
"""Mutation check of the test suite: plant small semantic defects, one at a time, in a scratch copy
of the repository and run the tests that should catch each; every mutant must be killed.

usage: python3 tools/mutants/run_mutants.py [--scratch DIR] [--only ID[,ID...]] [--list] [--keep]

* The scratch copy is DIR/src (default /tmp/dvanet-mutants): the tracked files of the working tree
  (`git ls-files`, so uncommitted edits are included), configured and built once in DIR/build
  (Release, as the README builds), with its own kernel cache DIR/cache. The real tree is never
  written to.
* Each mutant is (id, file, old text, new text, ctest regex): `old` must occur exactly once in the
  file (else the mutant is STALE: the code moved and the list needs updating, reported and counted
  as a failure of the check). The file is patched, the tests' targets are rebuilt, `ctest -R regex`
  runs; a failing test (or a failing build of the tests) KILLS the mutant, a green run means it
  SURVIVED. The file is restored before the next one.
* Kinds besides source edits: data mutants (a float64 .npy fixture shifted, bytes of the bundled
  model flipped) and the oclgrind pass-through (oclgrind replaced by a script that runs the test
  binary on the normal driver, by reconfiguring DVANET_OCLGRIND for that one mutant).
* Output: one line per mutant and a summary `N killed, M survived, S stale`; exit 0 only when every
  mutant was killed. A JSON report is written to DIR/report.json.

A full run takes about 30-60 minutes on 2 cores (the initial build dominates; each mutant rebuilds
one file and relinks its tests). Results of the last full run: docs/testing.md.
"""
import argparse
import json
import os
import shutil
import struct
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

NET = "^test_network$"
# (id, file, old, new, ctest regex, what the defect is)
MUTANTS = [
    ("pad_off_by_one", "src/model/model.cpp",
     "const int top = Hp - im.height;", "const int top = Hp - im.height - (Hp > im.height ? 1 : 0);",
     NET, "top padding one row short (image shifted up by one row inside the padded plane)"),
    ("bgr_for_rgb", "src/model/model.cpp",
     "* im.width + x) * 3 + c]) / 255.0f;", "* im.width + x) * 3 + (2 - c)]) / 255.0f;",
     NET + "|^test_cli$", "images fed as BGR instead of RGB"),
    ("mask_quirk_inverted", "src/ops/attention.cpp",
     "const int mask_on = (pad_b > 0 && pad_r > 0) ? 1 : 0;",
     "const int mask_on = (pad_b > 0 || pad_r > 0) ? 1 : 0;",
     NET + "|^test_attention$", "attention mask applied when only one side is padded"),
    ("regression_bias_1e-3", "cl/regression.cl",
     "RSTORE(wsum / sum, 0, r);", "RSTORE(wsum / sum + 1e-3f, 0, r);",
     NET, "+1e-3 px bias in the soft-argmin"),
    ("leaky_slope", "cl/common.cl",
     "return select((v) * 0.01f, (v), (v) >= (T)(0.0f));", "return select((v) * 0.02f, (v), (v) >= (T)(0.0f));",
     NET + "|^test_conv3d$", "LeakyReLU slope 0.02 instead of 0.01"),
    ("deconv_tap_parity", "cl/deconv3d.cl",
     "  *i0 = o >> 1;", "  *i0 = (o + 1) >> 1;",
     "^test_deconv3d$|" + NET, "wrong tap/stride arithmetic in the transposed convolution (z and y axes)"),
    ("mbconv_residual_dropped", "src/model/network.cpp",
     "m.residual ? &in : nullptr", "nullptr",
     NET, "the MBConv residual connection dropped"),
    ("default_maxdisp", "include/dvanet/weights.hpp",
     "constexpr int kPaperMaxdisp = 192;", "constexpr int kPaperMaxdisp = 128;",
     "^test_cli$|^test_convert$", "the default maxdisp of original checkpoints 128 instead of 192"),
    ("metadata_maxdisp_ignored", "src/model/model.cpp",
     "const int maxdisp = o.maxdisp != 0 ? o.maxdisp : model_maxdisp(meta, o.weights);",
     "const int maxdisp = o.maxdisp != 0 ? o.maxdisp : kPaperMaxdisp;",
     "^test_cli$|^test_convert$", "a model's own maxdisp (metadata) ignored"),
    ("safetensors_truncation_accepted", "src/weights/safetensors.cpp",
     "    if (it.end > data_size)\n", "    if (it.end > data_size + 4096)\n",
     "^test_weights$", "a tensor running past the end of the file accepted"),
    ("bn_eps", "src/ops/batchnorm.cpp",
     "const double v = double(var[c]) + 1e-5;", "const double v = double(var[c]) + 1e-3;",
     NET, "BatchNorm eps 1e-3 instead of 1e-5"),
    ("pfm_row_order", "src/io/pfm.cpp",
     "for (int y = height - 1; y >= 0; --y) {  // bottom row first",
     "for (int y = 0; y < height; ++y) {  // bottom row first",
     "^test_io$|^test_cli$", "PFM rows written top to bottom"),
    ("png16_scale", "src/io/outputs.cpp",
     "const double v = std::round(double(d) * 256.0);", "const double v = std::round(double(d) * 255.0);",
     "^test_io$|^test_cli$", "16-bit PNG scaled by 255 instead of 256"),
    ("depth_weights_31", "cl/upsample2d.cl",
     "num / (den * (float)(C - 1))", "num / (den * (float)C)",
     NET + "|^test_upsample2d$", "depth regression weights c/32 instead of c/31"),
    ("diff_volume_shift", "cl/diff_volume.cl",
     "if (x >= d) {\n      __global const float* rd = r - d;",
     "if (x >= d + 1) {\n      __global const float* rd = r - d - 1;",
     NET + "|^test_diff_volume$", "difference volume shifted by one disparity"),
    # confidence, validity, scale (docs/design.md "Confidence", "Validity", "Scale")
    ("confidence_window_1px", "cl/regression.cl",
     "(int)ceil(dh - 2.0f)), hi = min(maxdisp - 1, (int)floor(dh + 2.0f));",
     "(int)ceil(dh - 1.0f)), hi = min(maxdisp - 1, (int)floor(dh + 1.0f));",
     "^test_regression$|^test_stereo$", "confidence summed over +-1 px instead of +-2 px"),
    ("lr_check_wrong_side", "src/model/stereo_post.cpp",
     "std::lround(double(x) - double(d));", "std::lround(double(x) + double(d));",
     "^test_stereo$|^test_cli_stereo$", "the left-right check reads the right view at x + d"),
    ("scale_not_divided", "src/model/model.cpp",
     "const float to_full = float(W) / float(Ws);", "const float to_full = 1.0f;",
     "^test_stereo$|^test_cli_stereo$", "scaled disparities returned in network pixels"),
    ("invalid_not_marked", "src/model/stereo_post.cpp",
     "if (!valid[i]) disp[i] = std::numeric_limits<float>::infinity();", "(void)valid[i];",
     "^test_stereo$|^test_cli_stereo$", "invalid pixels keep their disparity"),
    # data and tool mutants
    ("fixture_shift_1.5e-3", "tests/data/e2e/official/disparity_fp64.npy", "@npy_add", 1.5e-3,
     NET, "the official float64 disparity shifted by +1.5e-3 px (what a wrong constant would do)"),
    ("bundled_bytes_flipped", "models/dvanet_synth.safetensors", "@flip", 4096,
     "^test_bundled$", "a few bytes of the bundled model's weights flipped"),
    ("oclgrind_pass_through", "(cmake)", "@oclgrind", None,
     "^oclgrind_", "oclgrind replaced by a pass-through to the normal driver"),
    ("oclgrind_pass_through_canary", "(cmake)", "@oclgrind", None,
     "^oclgrind_canary$", "the same, caught by the canary alone"),
]


def sh(cmd, cwd, log, env=None, check=True):
    with open(log, "a") as f:
        f.write(f"\n$ {cmd}\n")
        f.flush()
        r = subprocess.run(cmd, shell=True, cwd=cwd, stdout=f, stderr=subprocess.STDOUT, env=env)
    if check and r.returncode != 0:
        raise RuntimeError(f"`{cmd}` failed (exit {r.returncode}); see {log}")
    return r.returncode


def copy_tree(dst):
    files = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, check=True,
                           stdout=subprocess.PIPE).stdout.split(b"\0")
    keep = {f.decode() for f in files if f}
    # files that are no longer in the tree (moved or deleted since the last run) go
    for root, _, names in os.walk(dst):
        for n in names:
            rel = os.path.relpath(os.path.join(root, n), dst)
            if rel not in keep:
                os.remove(os.path.join(root, n))
    for f in files:
        if not f:
            continue
        rel = f.decode()
        s, d = os.path.join(REPO, rel), os.path.join(dst, rel)
        if not os.path.isfile(s):
            continue
        os.makedirs(os.path.dirname(d), exist_ok=True)
        if not os.path.exists(d) or open(s, "rb").read() != open(d, "rb").read():
            shutil.copy2(s, d)
    shared = os.path.join(os.path.dirname(REPO), "shared")
    link = os.path.join(os.path.dirname(dst), "shared")
    if os.path.isdir(shared) and not os.path.exists(link):
        os.symlink(shared, link)


def npy_add(path, delta):
    b = bytearray(open(path, "rb").read())
    assert b[:6] == b"\x93NUMPY" and b[6] == 1, path
    hl = struct.unpack("<H", b[8:10])[0]
    off = 10 + hl
    header = b[10:off].decode("latin1")
    assert "'<f8'" in header, header
    n = (len(b) - off) // 8
    vals = struct.unpack(f"<{n}d", b[off:])
    b[off:] = struct.pack(f"<{n}d", *[v + delta for v in vals])
    return bytes(b)


def flip(path, at):
    b = bytearray(open(path, "rb").read())
    n = struct.unpack("<Q", b[:8])[0]
    base = 8 + n + at  # inside the tensor data, away from the header
    for i in range(0, 64, 8):
        b[base + i] ^= 0x40
    return bytes(b)


def test_targets(build, regex):
    """Executables behind the ctest names that `regex` selects (ctest -N)."""
    out = subprocess.run(["ctest", "-N", "-R", regex], cwd=build, stdout=subprocess.PIPE,
                         text=True).stdout
    names = [l.split(":", 1)[1].strip() for l in out.splitlines() if "Test" in l and "#" in l]
    targets = set()
    for n in names:
        targets.add("test_kernels_small" if n.startswith("oclgrind_") else n)
    return sorted(targets)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scratch", default="/tmp/dvanet-mutants")
    ap.add_argument("--only", default="")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder afterwards")
    args = ap.parse_args()
    muts = MUTANTS
    if args.only:
        want = set(args.only.split(","))
        muts = [m for m in MUTANTS if m[0] in want]
        missing = want - {m[0] for m in muts}
        if missing:
            sys.exit(f"unknown mutant(s): {sorted(missing)}")
    if args.list:
        for m in muts:
            print(f"{m[0]:32s} {m[1]:45s} {m[5]}")
        return 0
    src, build = os.path.join(args.scratch, "src"), os.path.join(args.scratch, "build")
    log = os.path.join(args.scratch, "log.txt")
    os.makedirs(src, exist_ok=True)
    copy_tree(src)
    env = dict(os.environ, DVANET_CL_CACHE_DIR=os.path.join(args.scratch, "cache"))
    t0 = time.time()
    sh(f"cmake -S {src} -B {build} -DCMAKE_BUILD_TYPE=Release", src, log, env)
    sh(f"cmake --build {build} -j2", src, log, env)
    print(f"scratch build ready in {time.time() - t0:.0f} s ({build}); log {log}", flush=True)
    # the unmutated tests must pass first, or the check means nothing
    regexes = sorted({m[4] for m in muts})
    base = sh(f"ctest --test-dir {build} -R '{'|'.join(regexes)}'", src, log, env, check=False)
    if base != 0:
        print("the tests fail WITHOUT any mutant: fix them first (see the log)")
        return 2
    results = []
    for mid, rel, old, new, regex, what in muts:
        t1 = time.time()
        status = "?"
        if old == "@oclgrind":
            fake = os.path.join(args.scratch, "fake_oclgrind")
            with open(fake, "w") as f:
                f.write("#!/bin/sh\n# pass-through: drop oclgrind's options, run the program on the normal driver\n"
                        "while [ $# -gt 0 ]; do case \"$1\" in --build-options) shift 2;; -*) shift;; *) break;; esac; done\n"
                        "exec \"$@\"\n")
            os.chmod(fake, 0o755)
            sh(f"cmake -S {src} -B {build} -DDVANET_OCLGRIND={fake}", src, log, env)
            rc = sh(f"ctest --test-dir {build} -R '{regex}'", src, log, env, check=False)
            real = shutil.which("oclgrind") or "DVANET_OCLGRIND-NOTFOUND"
            sh(f"cmake -S {src} -B {build} -DDVANET_OCLGRIND={real}", src, log, env)
            status = "killed" if rc != 0 else "SURVIVED"
        else:
            path = os.path.join(src, rel)
            orig = open(path, "rb").read()
            if old == "@npy_add":
                mutated = npy_add(path, new)
            elif old == "@flip":
                mutated = flip(path, new)
            else:
                text = orig.decode()
                if text.count(old) != 1:
                    status = "STALE"
                    mutated = None
                else:
                    mutated = text.replace(old, new).encode()
            if mutated is not None:
                try:
                    open(path, "wb").write(mutated)
                    targets = " ".join(test_targets(build, regex))
                    brc = sh(f"cmake --build {build} -j2 --target {targets}", src, log, env, check=False)
                    if brc != 0:
                        status = "killed (build)"
                    else:
                        rc = sh(f"ctest --test-dir {build} -R '{regex}'", src, log, env, check=False)
                        status = "killed" if rc != 0 else "SURVIVED"
                finally:
                    open(path, "wb").write(orig)
                    os.utime(path)
        dt = time.time() - t1
        print(f"{mid:32s} {status:15s} {dt:6.0f} s  {what}", flush=True)
        results.append({"id": mid, "file": rel, "status": status, "seconds": round(dt), "what": what,
                        "tests": regex})
    # rebuild the unmutated tree so the scratch build is left consistent
    sh(f"cmake --build {build} -j2", src, log, env, check=False)
    k = sum(r["status"].startswith("killed") for r in results)
    s = sum(r["status"] == "SURVIVED" for r in results)
    st = sum(r["status"] == "STALE" for r in results)
    json.dump({"results": results, "killed": k, "survived": s, "stale": st,
               "seconds": round(time.time() - t0)}, open(os.path.join(args.scratch, "report.json"), "w"),
              indent=1)
    print(f"mutants: {k} killed, {s} survived, {st} stale ({time.time() - t0:.0f} s)")
    if not args.keep and s == 0 and st == 0:
        pass  # the scratch build is reused by the next run (incremental)
    return 0 if (s == 0 and st == 0) else 1


if __name__ == "__main__":
    sys.exit(main())
