#!/usr/bin/env bash
# The ratio of dvanet-cl to one peer at one size, robust to a machine whose speed drifts: ROUNDS
# rounds, each a dvanet_bench run (every device / variant in VARIANTS) followed by the peer, each
# the median of RUNS runs after a warm-up; prints every round's medians and, per variant, the median
# over rounds of (dvanet-cl time / peer time) (below 1 = dvanet-cl is faster).
#   bench/alternate.sh [BUILD_DIR]
# Environment: SIZE=256x512:192, PEER=openvino-f32 (openvino-f32 | openvino | onnxruntime), ROUNDS=3,
#   RUNS=3, THREADS=2, OUT=$BUILD/bench-out (run_bench.sh's: the inputs, the ONNX export and the
#   peer venvs must already be there, i.e. run bench/run_bench.sh once first),
#   VARIANTS="pocl:0 pocl-direct:0:DVANET_CONV3D=direct intel:intel intel-direct:intel:DVANET_CONV3D=direct"
#   (NAME:DEVICE[:ENV=VALUE,...]; DEVICE "intel" = Intel's runtime, made visible by tools/intel_ocl.sh
#   in INTEL_OCL_DIR, default $BUILD/intel-ocl). Every variant runs with DVANET_TUNING=off.
#   BASE=<another build dir>: every variant also runs from that build (as NAME@base, just before
#   NAME in each round), for before / after comparisons of two commits on the same drifting machine.
set -uo pipefail
cd "$(dirname "$0")/.."
source bench/intel_device.sh
BUILD=${1:-build}
SIZE=${SIZE:-256x512:192}
PEER=${PEER:-openvino-f32}
ROUNDS=${ROUNDS:-3}
RUNS=${RUNS:-3}
THREADS=${THREADS:-2}
OUT=${OUT:-$BUILD/bench-out}
VARIANTS=${VARIANTS:-"pocl:0 pocl-direct:0:DVANET_CONV3D=direct intel:intel intel-direct:intel:DVANET_CONV3D=direct"}
BASE=${BASE:-}
[ -z "$BASE" ] || [ -x "$BASE/dvanet_bench" ] || { echo "alternate.sh: $BASE/dvanet_bench missing" >&2; exit 2; }
# Every run of a round as NAME:DEVICE:ENVS:BUILD_DIR (NAME@base first where BASE is set).
ALL=$(for v in $VARIANTS; do
  IFS=: read -r n d e <<<"$v"
  [ -n "$BASE" ] && echo "$n@base:$d:$e:$BASE"
  echo "$n:$d:$e:$BUILD"
done | tr '\n' ' ')
WEIGHTS=${WEIGHTS:-tests/data/e2e/official/weights.ckpt}
inp="$OUT/in_${SIZE/:/_}.npz"
onnx="$OUT/onnx/dvanet_${SIZE/:/_}.onnx"
case $PEER in
  openvino*) py=$BUILD/bench-venvs/openvino/bin/python ;;
  onnxruntime) py=$BUILD/bench-venvs/onnxruntime/bin/python ;;
  *) echo "alternate.sh: PEER must be openvino-f32, openvino or onnxruntime" >&2; exit 2 ;;
esac
for f in "$inp" "$onnx" "$py"; do [ -e "$f" ] || { echo "alternate.sh: $f missing: run bench/run_bench.sh first" >&2; exit 2; }; done
intel_dev=""
if [[ " $VARIANTS " == *":intel"* ]]; then
  env_txt=$(tools/intel_ocl.sh "${INTEL_OCL_DIR:-$BUILD/intel-ocl}" 2>/dev/null) || { echo "alternate.sh: tools/intel_ocl.sh failed" >&2; exit 2; }
  eval "$env_txt"
  intel_dev=$(intel_device_index "$BUILD/dvanet_cl")
  [ -n "$intel_dev" ] || { echo "alternate.sh: Intel's OpenCL platform is not visible" >&2; exit 2; }
fi
echo "alternate.sh: $(date -u '+%Y-%m-%d %H:%M UTC'), $(python3 tools/bench/cpu_kind.py), $(nproc) cores, size $SIZE, peer $PEER, $ROUNDS rounds x $RUNS runs, load $(cut -d' ' -f1-3 /proc/loadavg)"
declare -A ratios=()
for r in $(seq "$ROUNDS"); do
  line="round $r:"
  declare -A t=()
  for v in $ALL; do
    IFS=: read -r name dev envs bdir <<<"$v"
    [ "$dev" = intel ] && dev=$intel_dev
    IFS=, read -ra ev <<<"${envs:-}"
    ms=$(env DVANET_TUNING=off "${ev[@]}" "$bdir/dvanet_bench" --device "$dev" --weights "$WEIGHTS" --runs "$RUNS" --size "$SIZE" 2>&1 \
         | sed -n 's/.*median \([0-9.]*\) ms.*/\1/p' | head -1)
    t[$name]=${ms:-nan}
    line="$line $name ${ms:-failed} ms,"
  done
  pms=$("$py" tools/bench/bench_peer.py --peer "$PEER" --inputs "$inp" --size "$SIZE" --runs "$RUNS" --threads "$THREADS" --onnx "$onnx" 2>/dev/null \
        | tail -1 | /usr/bin/python3 -c 'import json,sys; print(json.loads(sys.stdin.read()).get("median_ms","nan"))' 2>/dev/null)
  echo "$line $PEER ${pms:-failed} ms"
  for v in $ALL; do
    name=${v%%:*}
    ratios[$name]="${ratios[$name]:-} $(/usr/bin/python3 -c "import sys; a,b=float(sys.argv[1]),float(sys.argv[2]); print(f'{a/b:.3f}')" "${t[$name]}" "${pms:-nan}" 2>/dev/null || echo nan)"
  done
  unset t
done
for v in $ALL; do
  name=${v%%:*}
  /usr/bin/python3 -c "import statistics,sys; r=[float(x) for x in sys.argv[2:]]; print(f'{sys.argv[1]} / $PEER: median {statistics.median(r):.2f} (rounds: {\" \".join(sys.argv[2:])})')" "$name" ${ratios[$name]}
done
