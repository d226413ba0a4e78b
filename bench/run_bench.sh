#!/usr/bin/env bash
# Runs dvanet_bench with its peers on this machine and writes bench/RESULTS.md.
#   bench/run_bench.sh [BUILD_DIR] [RUNS]
# Peers, in the same run on the same inputs: the PyTorch reference model on CPU (TORCH_PY, default
# /work/torchenv/bin/python when present — a current PyPI torch —, else Debian's /usr/bin/python3),
# the OpenBLAS SGEMM ceiling (numpy), CLBlast SGEMM on the same OpenCL device, untuned and tuned.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
RUNS=${2:-5}
DEVICE=${DEVICE:-0}
THREADS=${THREADS:-$(nproc)}
WEIGHTS=${WEIGHTS:-tests/data/e2e/official/weights.ckpt}
SIZES=${SIZES:-"256x512:192 384x1248:192 512x960:64"}
TORCH_PY=${TORCH_PY:-$( [ -x /work/torchenv/bin/python ] && echo /work/torchenv/bin/python || echo /usr/bin/python3 )}
# Raw outputs stay in $OUT (a failing peer does not lose the others' figures).
OUT=${OUT:-$BUILD/bench-out}
mkdir -p "$OUT"

cmake --build "$BUILD" --target dvanet_bench clblast_sgemm dvanet_cl dvanet_tune -j2 >/dev/null
size_args=()
for s in $SIZES; do size_args+=(--size "$s"); done
FIRST=${SIZES%% *}

echo "== CLBlast SGEMM untuned / tuned"
"$BUILD/clblast_sgemm" --device "$DEVICE" --n 2048 | tee "$OUT/clblast.txt"
if command -v clblast_tuner_xgemm >/dev/null; then
  (cd "$OUT" && timeout 900 clblast_tuner_xgemm -platform 0 -device "$DEVICE" -precision 32 -m 512 -n 512 -k 512 -fraction 0.05 -runs 1 >/dev/null 2>&1 || true)
  tuned=$(ls "$OUT"/clblast_xgemm_*_32.json 2>/dev/null | head -1 || true)
  if [ -n "$tuned" ]; then
    cp "$tuned" bench/clblast_xgemm_tuned.json
    "$BUILD/clblast_sgemm" --device "$DEVICE" --n 2048 --tuned "$tuned" | tee -a "$OUT/clblast.txt"
  fi
fi


echo "== autotuner (dvanet_tune: writes this device's tuning file, used by every run below)"
clb=()
[ -f bench/clblast_xgemm_tuned.json ] && [ -n "${tuned:-}" ] && clb=(--clblast-json "$tuned")
"$BUILD/dvanet_tune" --device "$DEVICE" --runs 3 "${clb[@]}" | tee "$OUT/tune.txt"

echo "== cold and warm start (time from launch to the end of the first 64x64 pair, maxdisp 64)"
/usr/bin/python3 - "$BUILD" "$WEIGHTS" "$OUT" <<'PY' > "$OUT/start.json"
import json, os, subprocess, sys, tempfile, time, cv2
build, weights, out = sys.argv[1:4]
pair = cv2.imread("examples/motorcycle_pair.png")
h, w = pair.shape[:2]
small = cv2.hconcat([pair[:64, :64], pair[:64, w // 2:w // 2 + 64]])
cv2.imwrite(os.path.join(out, "small.png"), small)
# cold: our program cache and PoCL's own kernel cache both empty; warm: both filled by the cold run.
cache, pocl_cache = tempfile.mkdtemp(), tempfile.mkdtemp()
res = {}
for name in ("cold", "warm", "warm2"):
    env = dict(os.environ, DVANET_CL_CACHE_DIR=cache, POCL_CACHE_DIR=pocl_cache)
    t0 = time.perf_counter()
    subprocess.run([os.path.join(build, "dvanet_cl"), "-q", "--maxdisp", "64", "-w", weights, "-o", out,
                    os.path.join(out, "small.png")], check=True, env=env)
    res[name] = time.perf_counter() - t0
print(json.dumps(res))
PY
cat "$OUT/start.json"

echo "== dvanet_bench"
"$BUILD/dvanet_bench" --device "$DEVICE" --weights "$WEIGHTS" --runs "$RUNS" "${size_args[@]}" --json "$OUT/dvanet.json" | tee "$OUT/dvanet.txt"
echo "== dvanet_bench at the first size: built-in defaults (no tuning file) and the direct conv3d kernel (no Winograd)"
DVANET_TUNING=off "$BUILD/dvanet_bench" --device "$DEVICE" --weights "$WEIGHTS" --runs 3 --size "$FIRST" --json "$OUT/dvanet_default.json" | tee "$OUT/dvanet_default.txt"
DVANET_CONV3D=direct "$BUILD/dvanet_bench" --device "$DEVICE" --weights "$WEIGHTS" --runs 3 --size "$FIRST" --json "$OUT/dvanet_direct.json" | tee "$OUT/dvanet_direct.txt"
DVANET_WINOGRAD_M=4 "$BUILD/dvanet_bench" --device "$DEVICE" --weights "$WEIGHTS" --runs 3 --size "$FIRST" --json "$OUT/dvanet_f4.json" | tee "$OUT/dvanet_f4.txt"
echo "== dvanet_bench --profile (per layer, first size)"
"$BUILD/dvanet_bench" --device "$DEVICE" --weights "$WEIGHTS" --runs 1 --size "${SIZES%% *}" --profile --json "$OUT/profile.json" > "$OUT/profile.txt"

echo "== PyTorch reference ($TORCH_PY, $THREADS threads)"
"$TORCH_PY" tools/bench/bench_torch.py --weights "$WEIGHTS" --runs "$RUNS" --threads "$THREADS" "${size_args[@]}" | tee "$OUT/torch.jsonl"

echo "== OpenBLAS SGEMM ceiling"
"$TORCH_PY" tools/bench/sgemm_ceiling.py --n 4096 | tee "$OUT/sgemm.json"

/usr/bin/python3 - "$OUT" "$RUNS" "$TORCH_PY" "$THREADS" <<'PY'
import json, os, platform, subprocess, sys, datetime
out, runs, torch_py, threads = sys.argv[1:5]
dv = json.load(open(os.path.join(out, "dvanet.json")))
torch_rows = [json.loads(l) for l in open(os.path.join(out, "torch.jsonl")) if l.strip()]
sg = json.load(open(os.path.join(out, "sgemm.json")))
start = json.load(open(os.path.join(out, "start.json")))
prof = json.load(open(os.path.join(out, "profile.json")))
cpu = [l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")]
lines = []
lines.append(f"## {datetime.date.today()} — {cpu[0] if cpu else platform.processor()}, {os.cpu_count()} cores, OpenCL device: {dv['device']}")
lines.append("")
lines.append(f"Command: `bench/run_bench.sh` (runs={runs}, {threads} threads for the peers; torch: {torch_py}).")
lines.append("")
lines.append("| size | maxdisp | dvanet-cl median (ms) | PyTorch CPU median (ms) | PyTorch / dvanet-cl | dvanet-cl GFLOP/s | % of OpenBLAS SGEMM | dvanet-cl peak device MiB | PyTorch peak RSS MiB |")
lines.append("|---|---|---|---|---|---|---|---|---|")
for d in dv["sizes"]:
    t = next((r for r in torch_rows if r["height"] == d["height"] and r["width"] == d["width"] and r["maxdisp"] == d["maxdisp"]), None)
    gf = 2 * d["gmac"] / (d["median_ms"] * 1e-3)
    lines.append(f"| {d['height']}x{d['width']} | {d['maxdisp']} | {d['median_ms']:.0f} | {t['median_ms']:.0f} | {t['median_ms'] / d['median_ms']:.2f} | {gf:.1f} | {100 * gf / sg['gflops']:.0f} % | {d['peak_bytes'] / 2**20:.0f} | {t['peak_rss_mib']:.0f} |" if t else
                 f"| {d['height']}x{d['width']} | {d['maxdisp']} | {d['median_ms']:.0f} | – | – | {gf:.1f} | {100 * gf / sg['gflops']:.0f} % | {d['peak_bytes'] / 2**20:.0f} | – |")
lines.append("")
lines.append(f"OpenBLAS SGEMM ceiling (numpy {sg['numpy']}, {sg['n']}^3): {sg['gflops']:.1f} GFLOP/s. PyTorch: {torch_rows[0]['torch'] if torch_rows else '?'}.")
lines.append("")
dd = json.load(open(os.path.join(out, "dvanet_default.json")))["sizes"][0]
dr = json.load(open(os.path.join(out, "dvanet_direct.json")))["sizes"][0]
d4 = json.load(open(os.path.join(out, "dvanet_f4.json")))["sizes"][0]
d0 = dv["sizes"][0]
lines.append(f"At {d0['height']}x{d0['width']}/{d0['maxdisp']}: tuned (this run's tuning file) {d0['median_ms']:.0f} ms; built-in defaults (DVANET_TUNING=off) {dd['median_ms']:.0f} ms ({dd['median_ms'] / d0['median_ms']:.2f}x the tuned time); direct conv3d instead of Winograd (DVANET_CONV3D=direct) {dr['median_ms']:.0f} ms ({dr['median_ms'] / d0['median_ms']:.2f}x); Winograd F(4) instead of F(2) (DVANET_WINOGRAD_M=4, opt-in) {d4['median_ms']:.0f} ms ({d4['median_ms'] / d0['median_ms']:.2f}x). Medians of 3 runs for these three.")
lines.append("")
lines.append("Autotuner (`dvanet_tune --runs 3`) choices on this device:")
lines.append("")
lines.append("```")
lines += [l.rstrip() for l in open(os.path.join(out, "tune.txt"))]
lines.append("```")
lines.append("")
lines.append("CLBlast SGEMM on the same device:")
lines.append("")
for l in open(os.path.join(out, "clblast.txt")):
    lines.append(f"- {l.strip()}")
lines.append("")
lines.append(f"Start-up (launch to the end of a 64x64 pair, maxdisp 64, including the pair itself): cold (empty dvanet-cl program cache and PoCL kernel cache) {start['cold']:.2f} s, warm {start['warm']:.2f} s, again {start['warm2']:.2f} s.")
lines.append("")
for d in dv["sizes"]:
    lines.append(f"Stages at {d['height']}x{d['width']}/{d['maxdisp']}: " + ", ".join(f"{k} {v:.0f} ms" for k, v in d["stages"].items()))
lines.append("")
p = prof["sizes"][0]
lines.append(f"Per layer at {p['height']}x{p['width']}/{p['maxdisp']} (profiled run, kernel time):")
lines.append("")
lines.append("| layer | ms | MMAC | GFLOP/s |")
lines.append("|---|---|---|---|")
for k, v in sorted(p["layers"].items(), key=lambda kv: -kv[1]):
    m = p.get("layer_macs", {}).get(k, 0)
    lines.append(f"| {k} | {v:.1f} | {m * 1e-6:.0f} | {2 * m / (v * 1e6) if v > 0 and m else 0:.1f} |")
lines.append("")
path = "bench/RESULTS.md"
old = open(path).read() if os.path.exists(path) else "# Benchmark results\n\nNewest first. Reproduce with the command of each section.\n\n"
head, _, rest = old.partition("\n## ")
new = head.rstrip() + "\n\n" + "\n".join(lines) + ("\n## " + rest if rest else "")
open(path, "w").write(new)
print("\n".join(lines))
PY
