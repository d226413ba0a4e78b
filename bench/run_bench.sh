#!/usr/bin/env bash
# Runs dvanet_bench and its peers on this machine and writes a new section of bench/RESULTS_ARCHIVE.md (and the
# peer table of README.md, between its peer-table markers).
#   bench/run_bench.sh [BUILD_DIR] [RUNS]
# Selectable (environment):
#   SIZES="256x512:192 384x1248:192"   sizes HxW:maxdisp (H, W multiples of 32)
#   PEERS="openvino-f32 openvino onnxruntime torch-pypi torch-debian"   peers to run (any subset, or "")
#   EXTRAS="sgemm profile clblast tune start variants intel"   the side measurements (any subset); intel:
#     dvanet-cl on Intel's OpenCL CPU runtime too (tools/intel_ocl.sh installs it into INTEL_OCL_DIR,
#     default $BUILD/intel-ocl),
#     built-in defaults and the direct 3D path forced, at every size: rows of the same table
#   RUNS=5 (or the 2nd argument), THREADS=2 (every peer's thread count), DEVICE=0 (OpenCL device)
#   WEIGHTS=tests/data/e2e/official/weights.ckpt, FIXTURE=tests/data/e2e/official (accuracy vs float64)
#   BENCH_VENVS=$BUILD/bench-venvs (one venv per peer, created on demand from PyPI; pip logs there)
#   TORCH_PYPI_PY (default /work/torchenv/bin/python when it has torch, else a venv "torch" here)
#   NOTE="..." a sentence written beside the figures (e.g. how loaded the machine was)
#   PEER_TIMEOUT=1800 seconds per peer and size; RESULTS=bench/RESULTS_ARCHIVE.md; UPDATE_README=1 (0: not README.md)
# A peer that fails to install or to run is a "failed" row of the table; it never stops the others.
# Raw outputs stay in $OUT (default $BUILD/bench-out). Nothing here is needed by the tests or CI.
set -uo pipefail
cd "$(dirname "$0")/.."
source bench/intel_device.sh
BUILD=${1:-${BUILD:-build}}
RUNS=${2:-${RUNS:-5}}
DEVICE=${DEVICE:-0}
THREADS=${THREADS:-2}
WEIGHTS=${WEIGHTS:-tests/data/e2e/official/weights.ckpt}
FIXTURE=${FIXTURE:-tests/data/e2e/official}
SIZES=${SIZES:-"256x512:192 384x1248:192"}
PEERS=${PEERS-"openvino-f32 openvino onnxruntime torch-pypi torch-debian"}
EXTRAS=${EXTRAS-"sgemm profile clblast tune start variants intel"}
BENCH_VENVS=${BENCH_VENVS:-$BUILD/bench-venvs}
PEER_TIMEOUT=${PEER_TIMEOUT:-1800}
OUT=${OUT:-$BUILD/bench-out}
has() { case " $1 " in *" $2 "*) return 0 ;; *) return 1 ;; esac; }
for p in $PEERS; do has "openvino-f32 openvino onnxruntime torch-pypi torch-debian" "$p" \
  || { echo "run_bench: PEERS: unknown peer '$p' (openvino-f32 openvino onnxruntime torch-pypi torch-debian)" >&2; exit 2; }; done
for x in $EXTRAS; do has "sgemm profile clblast tune start variants intel" "$x" \
  || { echo "run_bench: EXTRAS: unknown part '$x' (sgemm profile clblast tune start variants intel)" >&2; exit 2; }; done
for s in $SIZES; do [[ $s =~ ^[0-9]+x[0-9]+:[0-9]+$ ]] || { echo "run_bench: SIZES: bad size '$s' (want HxW:maxdisp)" >&2; exit 2; }; done
[ -n "$SIZES" ] || { echo "run_bench: SIZES is empty" >&2; exit 2; }
START_S=$(date +%s)
LOAD_START=$(cut -d' ' -f1-3 /proc/loadavg)
mkdir -p "$OUT" "$BENCH_VENVS"
rm -f "$OUT"/peers.jsonl "$OUT"/exports.jsonl "$OUT"/profile.json "$OUT"/sgemm.json "$OUT"/dvanet_acc.json \
      "$OUT"/clblast.txt "$OUT"/tune.txt "$OUT"/start.json "$OUT"/dvanet_default.json "$OUT"/dvanet_direct.json \
      "$OUT"/dvanet_f4.json "$OUT"/dvanet_intel.json "$OUT"/dvanet_intel_direct.json
log() { echo "== $*"; }
log "$(date -u '+%Y-%m-%d %H:%M UTC'), $(/usr/bin/python3 tools/bench/cpu_kind.py), $(nproc) cores, load $LOAD_START"
export OMP_NUM_THREADS=$THREADS
SYSPY=/usr/bin/python3  # Debian's: numpy + cv2 for the inputs and the summary
FIRST=${SIZES%% *}

targets=(dvanet_bench dvanet_cl)
has "$EXTRAS" clblast && targets+=(clblast_sgemm)
has "$EXTRAS" tune && targets+=(dvanet_tune)
cmake --build "$BUILD" --target "${targets[@]}" -j2 >/dev/null || { echo "run_bench: build of ${targets[*]} failed" >&2; exit 3; }

# ---- venvs, on demand: venv NAME PKG... -> prints the interpreter, or fails (log in $BENCH_VENVS/NAME.pip.log)
venv() {
  local name=$1; shift
  local dir=$BENCH_VENVS/$name
  if [ ! -x "$dir/bin/python" ] || ! "$dir/bin/python" -c "import ${IMPORT:-$name}" 2>/dev/null; then
    { $SYSPY -m venv "$dir" && "$dir/bin/pip" install --progress-bar off "$@"; } >"$BENCH_VENVS/$name.pip.log" 2>&1 || return 1
    "$dir/bin/python" -c "import ${IMPORT:-$name}" 2>>"$BENCH_VENVS/$name.pip.log" || return 1
  fi
  echo "$dir/bin/python"
}
torch_pypi() {
  local p=${TORCH_PYPI_PY:-/work/torchenv/bin/python}
  if [ -x "$p" ] && "$p" -c "import torch, numpy" 2>/dev/null; then echo "$p"; return 0; fi
  IMPORT=torch venv torch torch numpy
}
torch_debian() {
  if $SYSPY -c "import torch" 2>/dev/null; then echo $SYSPY; return 0; fi
  local sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
  { $sudo apt-get update -qq && $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends python3-torch; } \
    >"$BENCH_VENVS/torch-debian.apt.log" 2>&1 || return 1
  $SYSPY -c "import torch" 2>/dev/null && echo $SYSPY
}
peer_python() {
  case $1 in
    openvino|openvino-f32) IMPORT=openvino venv openvino openvino numpy ;;
    onnxruntime) IMPORT=onnxruntime venv onnxruntime onnxruntime numpy ;;
    torch-pypi) torch_pypi ;;
    torch-debian) torch_debian ;;
    *) return 1 ;;
  esac
}
fail_row() {  # fail_row PEER SIZE REASON
  $SYSPY -c 'import json,sys; print(json.dumps({"peer": sys.argv[1], "size": sys.argv[2], "error": sys.argv[3]}))' "$1" "$2" "$3" >>"$OUT/peers.jsonl"
}

# ---- inputs: the bundled pair at every size, and the fixture's own inputs (all peers read these files)
for s in $SIZES; do
  $SYSPY tools/bench/bench_peer.py --make-inputs "$OUT/in_${s/:/_}.npz" --size "$s" >/dev/null || { echo "run_bench: inputs for $s failed" >&2; exit 2; }
done
$SYSPY tools/bench/bench_peer.py --make-inputs "$OUT/fixture.npz" --fixture "$FIXTURE" >/dev/null || { echo "run_bench: fixture $FIXTURE unreadable" >&2; exit 2; }
FIX_MD=$(sed -n 's/^maxdisp=//p' "$FIXTURE/case.txt"); FIX_H=$(sed -n 's/^height=//p' "$FIXTURE/case.txt"); FIX_W=$(sed -n 's/^width=//p' "$FIXTURE/case.txt")
FIX_SIZE=${FIX_H}x${FIX_W}:${FIX_MD}

# ---- OpenBLAS SGEMM ceiling (sgemm_ceiling.py drops OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE itself)
ceiling=()
if has "$EXTRAS" sgemm; then
  log "OpenBLAS SGEMM ceiling ($THREADS threads)"
  if py=$(IMPORT=threadpoolctl venv numpy numpy threadpoolctl); then
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "$py" tools/bench/sgemm_ceiling.py --n 4096 --threads "$THREADS" | tee "$OUT/sgemm.json"
    [ -s "$OUT/sgemm.json" ] && ceiling=(--sgemm-json "$OUT/sgemm.json")
  else echo "run_bench: numpy venv failed (see $BENCH_VENVS/numpy.pip.log)"; fi
fi

# ---- CLBlast and the autotuner (the tuning file is used by every dvanet-cl run below)
if has "$EXTRAS" clblast; then
  log "CLBlast SGEMM untuned / tuned"
  "$BUILD/clblast_sgemm" --device "$DEVICE" --n 2048 | tee "$OUT/clblast.txt"
  if command -v clblast_tuner_xgemm >/dev/null; then
    (cd "$OUT" && timeout 900 clblast_tuner_xgemm -platform 0 -device "$DEVICE" -precision 32 -m 512 -n 512 -k 512 -fraction 0.05 -runs 1 >/dev/null 2>&1 || true)
    tuned=$(ls "$OUT"/clblast_xgemm_*_32.json 2>/dev/null | head -1 || true)
    if [ -n "$tuned" ]; then
      cp "$tuned" bench/clblast_xgemm_tuned.json
      "$BUILD/clblast_sgemm" --device "$DEVICE" --n 2048 --tuned "$tuned" | tee -a "$OUT/clblast.txt"
    fi
  fi
fi
if has "$EXTRAS" tune; then
  log "autotuner (dvanet_tune: writes this device's tuning file, used by every run below)"
  clb=(); [ -n "${tuned:-}" ] && clb=(--clblast-json "$tuned")
  "$BUILD/dvanet_tune" --device "$DEVICE" --runs 3 "${clb[@]}" | tee "$OUT/tune.txt"
fi
if has "$EXTRAS" start; then
  log "cold and warm start (launch to the end of the first 64x64 pair, maxdisp 64)"
  $SYSPY tools/bench/start_time.py "$BUILD" "$WEIGHTS" "$OUT" | tee "$OUT/start.json"
fi

# ---- dvanet-cl: time per size, the roofline per size (profiled run), its own accuracy on the fixture
size_args=(); for s in $SIZES; do size_args+=(--size "$s"); done
log "dvanet_bench ($SIZES, runs=$RUNS)"
"$BUILD/dvanet_bench" --device "$DEVICE" --weights "$WEIGHTS" --runs "$RUNS" "${size_args[@]}" --json "$OUT/dvanet.json" | tee "$OUT/dvanet.txt" \
  || { echo "run_bench: dvanet_bench failed" >&2; exit 3; }
if has "$EXTRAS" profile; then
  log "dvanet_bench --profile (roofline per layer)"
  "$BUILD/dvanet_bench" --device "$DEVICE" --weights "$WEIGHTS" --runs 1 "${size_args[@]}" --profile "${ceiling[@]}" --json "$OUT/profile.json" > "$OUT/profile.txt" \
    || echo "run_bench: dvanet_bench --profile failed"
fi
if has "$EXTRAS" variants; then
  log "dvanet_bench at $FIRST: built-in defaults, direct conv3d, Winograd F(4)"
  for v in "default DVANET_TUNING=off" "direct DVANET_CONV3D=direct" "f4 DVANET_WINOGRAD_M=4"; do
    env "${v#* }" "$BUILD/dvanet_bench" --device "$DEVICE" --weights "$WEIGHTS" --runs 3 --size "$FIRST" --json "$OUT/dvanet_${v%% *}.json" >"$OUT/dvanet_${v%% *}.txt" || true
  done
fi
if has "$EXTRAS" intel; then
  # A second OpenCL implementation on the same CPU, same sizes and runs; its own tuning file is not
  # used (DVANET_TUNING=off), so both rows are built-in defaults.
  log "dvanet_bench on Intel's OpenCL CPU runtime ($SIZES): built-in defaults, and DVANET_CONV3D=direct"
  if intel_env=$(tools/intel_ocl.sh "${INTEL_OCL_DIR:-$BUILD/intel-ocl}" 2>"$OUT/intel_ocl.log"); then
    (
      eval "$intel_env"
      idev=$(intel_device_index "$BUILD/dvanet_cl")
      [ -n "$idev" ] || { echo "run_bench: Intel's OpenCL platform not visible after tools/intel_ocl.sh"; exit 0; }
      for v in "intel DVANET_TUNING=off" "intel_direct DVANET_TUNING=off DVANET_CONV3D=direct"; do
        env ${v#* } "$BUILD/dvanet_bench" --device "$idev" --weights "$WEIGHTS" --runs "$RUNS" "${size_args[@]}" \
          --json "$OUT/dvanet_${v%% *}.json" >"$OUT/dvanet_${v%% *}.txt" 2>&1 || echo "run_bench: dvanet_bench (${v%% *}) failed"
      done
    )
  else echo "run_bench: tools/intel_ocl.sh failed (see $OUT/intel_ocl.log)"; fi
fi
log "dvanet-cl on the fixture ($FIX_SIZE) vs float64"
rm -rf "$OUT/fixture_out"
"$BUILD/dvanet_cl" -q -d "$DEVICE" --maxdisp "$FIX_MD" -w "$WEIGHTS" -o "$OUT/fixture_out" "$FIXTURE/left.png" "$FIXTURE/right.png" \
  && $SYSPY tools/bench/write_results.py --accuracy "$OUT/fixture_out/left_disp.pfm" "$FIXTURE" | tee "$OUT/dvanet_acc.json"

# ---- ONNX exports (Debian's torch 1.13 when present, else the PyPI torch, whose exporter needs the onnx
# package: installed with its two pure dependencies into $BENCH_VENVS/onnx-pkgs, PYTHONPATH only), checked
# with ONNX Runtime
export_env=()
if ! export_py=$(torch_debian); then
  export_py=$(torch_pypi || true)
  if [ -n "$export_py" ] && ! "$export_py" -c "import onnx" 2>/dev/null; then
    "$export_py" -m pip install --target "$BENCH_VENVS/onnx-pkgs" --no-deps onnx protobuf ml_dtypes \
      >"$BENCH_VENVS/onnx-pkgs.pip.log" 2>&1 || true
    export_env=(env "PYTHONPATH=$BENCH_VENVS/onnx-pkgs")
  fi
fi
check_py=$(peer_python onnxruntime || true)
onnx_for() {  # onnx_for SIZE -> path of the exported model ("" on failure); reused while newer than its sources
  local s=$1 f="$OUT/onnx/dvanet_${1/:/_}.onnx" inp="$OUT/in_${1/:/_}.npz"
  [ "$s" = "$FIX_SIZE" ] && inp="$OUT/fixture.npz"
  mkdir -p "$OUT/onnx"
  if [ ! -s "$f" ] || [ "$WEIGHTS" -nt "$f" ] || [ tools/reference/dvanet_ref.py -nt "$f" ] || [ tools/bench/export_onnx.py -nt "$f" ]; then
    [ -n "$export_py" ] || return 0
    local chk=(); [ -n "$check_py" ] && chk=(--check-python "$check_py")
    "${export_env[@]}" "$export_py" tools/bench/export_onnx.py --weights "$WEIGHTS" --size "$s" --inputs "$inp" --out "$f" --threads "$THREADS" "${chk[@]}" \
      2>"$f.log" | tee -a "$OUT/exports.jsonl" >/dev/null || { tail -1 "$f.log" >&2; return 0; }
  fi
  [ -s "$f" ] && echo "$f"
}
need_onnx=0; for p in $PEERS; do case $p in openvino*|onnxruntime) need_onnx=1 ;; esac; done
declare -A ONNX=()
if [ $need_onnx = 1 ]; then
  log "ONNX export ($export_py) + check ($check_py)"
  for s in $FIX_SIZE ${SIZES/$FIX_SIZE/}; do ONNX[$s]=$(onnx_for "$s"); echo "$s: ${ONNX[$s]:-failed}"; done
fi

# ---- the peers: same inputs, THREADS threads, median of RUNS after a warm-up; accuracy at the first size
for p in $PEERS; do
  log "peer $p"
  if ! py=$(peer_python "$p"); then
    for s in $SIZES; do fail_row "$p" "$s" "install failed (see $BENCH_VENVS)"; done
    continue
  fi
  for s in $SIZES; do
    args=(--peer "${p%-pypi}" --inputs "$OUT/in_${s/:/_}.npz" --size "$s" --runs "$RUNS" --threads "$THREADS")
    [ "$p" = torch-debian ] && args[1]=torch
    case $p in
      torch*) args+=(--weights "$WEIGHTS") ;;
      *) [ -n "${ONNX[$s]:-}" ] || { fail_row "$p" "$s" "no ONNX export for $s"; continue; }
         args+=(--onnx "${ONNX[$s]}") ;;
    esac
    if [ "$s" = "$FIRST" ]; then
      args+=(--fixture "$FIXTURE" --fixture-inputs "$OUT/fixture.npz")
      case $p in torch*) ;; *) args+=(--fixture-onnx "${ONNX[$FIX_SIZE]:-missing.onnx}") ;; esac
    fi
    line=$(timeout "$PEER_TIMEOUT" "$py" tools/bench/bench_peer.py "${args[@]}" 2>"$OUT/peer_${p}_${s/:/_}.log" | tail -1)
    if [ -n "$line" ]; then
      echo "$line" | $SYSPY -c 'import json,sys; d=json.loads(sys.stdin.read()); d.update(peer=sys.argv[1], size=sys.argv[2]); print(json.dumps(d))' "$p" "$s" >>"$OUT/peers.jsonl" \
        || fail_row "$p" "$s" "unreadable output: ${line:0:200}"
    else
      fail_row "$p" "$s" "no result (timeout ${PEER_TIMEOUT}s or crash: $(tail -1 "$OUT/peer_${p}_${s/:/_}.log" | cut -c1-200))"
    fi
    tail -1 "$OUT/peers.jsonl"
  done
done

# ---- the report
ELAPSED=$(( $(date +%s) - START_S ))
cmd="SIZES=\"$SIZES\" PEERS=\"$PEERS\" EXTRAS=\"$EXTRAS\" RUNS=$RUNS THREADS=$THREADS bench/run_bench.sh $BUILD"
$SYSPY tools/bench/write_results.py --out "$OUT" --command "$cmd" --elapsed "$ELAPSED" --load "$LOAD_START / $(cut -d' ' -f1-3 /proc/loadavg)" --runs "$RUNS" --threads "$THREADS" \
  --note "${NOTE:-}" --results "${RESULTS:-bench/RESULTS_ARCHIVE.md}" $( [ "${UPDATE_README:-1}" = 1 ] && echo --readme README.md )
