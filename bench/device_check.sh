#!/usr/bin/env bash
# The GPU check of issue 12 (point 6), run from inside the bundle that bench/make_device_bundle.sh
# builds: one prepared script for a machine with an NVIDIA GPU, no network and no packages.
#
#   ./device_check.sh [--out DIR] [--icd LIB] [--device N] [--sizes "256x512 384x1248"]
#                     [--maxdisp 192] [--warmup 2] [--reps 5] [--budget 450] [--cache DIR]
#                     [--no-profile] [--quick]
#
# It uses only what the bundle holds: its own dynamic loader, glibc, libstdc++, the ICD loader
# (ocl-icd), CLBlast, libdvanet and the fixtures; every program runs through the bundled
# ld-linux with --library-path, so an older glibc on the host does not matter. Steps:
#   1. find libnvidia-opencl.so.1 (/usr/local/nvidia, the usual lib dirs, LD_LIBRARY_PATH,
#      ldconfig -p, an existing nvidia.icd, a bounded find), or take --icd LIB (any OpenCL
#      driver: PoCL, Intel's CPU runtime; for tests), and write an ICD file for it into
#      OUT/icd.d (OCL_ICD_VENDORS), so that only this driver is seen;
#   2. list the devices; parity: the self-test of every kernel path (both direct-kernel mappings)
#      and the official fixture through every path (issue-3 limits: mean <= 2e-3, max <= 0.1 px
#      against float64);
#   3. benchmarks at each size with every path (auto; direct with DVANET_CONV3D_MAP=rows and
#      =linear; Winograd F(2) everywhere, F(4); CLBlast 3D; CLBlast 2D): the median of --reps runs
#      after --warmup runs, and the peak device memory; the per-layer profile at the first size.
# Every step has its own timeout (within what is left of --budget seconds, default 450: the whole
# script stays under 8 minutes), a failing step does not stop the others, and everything goes to
# OUT/device_check.json (rewritten after every step, so a killed run keeps what it measured) and
# OUT/device_check.log. Exit code: 0 when every step ran and passed, 1 otherwise, 2 bad usage, 3 when
# the bundle cannot run on this machine at all.
set -u
B=${BASH_SOURCE[0]%/*}
[ "$B" = "${BASH_SOURCE[0]}" ] && B=.
B=$(cd "$B" && pwd) || exit 2
LD="$B/lib/ld-linux-x86-64.so.2"
# Run under the bundle's own bash (5.2: EPOCHREALTIME), whatever shell the host has.
unset LD_PRELOAD   # a host preload would be loaded into the bundle's programs too
if [ -z "${DVANET_CHECK_REEXEC:-}" ]; then
  export DVANET_CHECK_REEXEC=1
  if ! "$LD" --library-path "$B/lib" "$B/bin/bash" -c true; then
    echo "device_check.sh: the bundle's own loader ($LD, glibc 2.36) cannot run on this machine" >&2
    exit 3
  fi
  exec "$LD" --library-path "$B/lib" "$B/bin/bash" "$B/device_check.sh" "$@"
fi
unset DVANET_CHECK_REEXEC
tool() { "$LD" --library-path "$B/lib" "$B/bin/$1" "${@:2}"; }   # a bundled tool (timeout, mkdir, ...)

OUT="" ICD="" DEVICE=0 SIZES="256x512 384x1248" MAXDISP=192 WARMUP=2 REPS=5 BUDGET=450 CACHE="" PROFILE=1
usage() { local n=0 l; while IFS= read -r l; do n=$((n + 1)); [ $n -ge 2 ] && [ $n -le 26 ] && printf '%s\n' "${l#\# }"; done < "$B/device_check.sh"; }
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT=$2; shift 2 ;;
    --icd) ICD=$2; shift 2 ;;
    --device) DEVICE=$2; shift 2 ;;
    --sizes) SIZES=$2; shift 2 ;;
    --maxdisp) MAXDISP=$2; shift 2 ;;
    --warmup) WARMUP=$2; shift 2 ;;
    --reps) REPS=$2; shift 2 ;;
    --budget) BUDGET=$2; shift 2 ;;
    --cache) CACHE=$2; shift 2 ;;
    --no-profile) PROFILE=0; shift ;;
    --quick) SIZES="64x128" MAXDISP=64 WARMUP=1 REPS=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "device_check.sh: unknown option '$1' (--help)" >&2; exit 2 ;;
  esac
done
for v in DEVICE MAXDISP WARMUP REPS BUDGET; do
  [[ ${!v} =~ ^[0-9]+$ ]] || { echo "device_check.sh: --${v,,} '${!v}': expected a non-negative integer" >&2; exit 2; }
done
[ -n "$ICD" ] && [ ! -f "$ICD" ] && { echo "device_check.sh: --icd $ICD: no such file" >&2; exit 2; }
[ -n "$OUT" ] || OUT="$PWD/device_check_out_$(printf '%(%Y%m%d_%H%M%S)T' -1)"
tool mkdir -p "$OUT/steps" "$OUT/icd.d" || { echo "device_check.sh: --out $OUT: cannot be created" >&2; exit 2; }
OUT=$(cd "$OUT" && pwd)
LOG="$OUT/device_check.log" JSON="$OUT/device_check.json"
: > "$LOG"
log() { printf '%s\n' "$*" | tee_log; }
tee_log() { local l; while IFS= read -r l; do printf '%s\n' "$l"; printf '%s\n' "$l" >> "$LOG"; done; }
jesc() { local s=${1//\\/\\\\}; s=${s//\"/\\\"}; s=${s//$'\t'/ }; s=${s//$'\r'/}; s=${s//$'\n'/\\n}; printf '%s' "$s"; }
T0=$EPOCHREALTIME
elapsed() { local n=${EPOCHREALTIME/./} t=${T0/./}; echo $(( (n - t) / 1000000 )); }

# The environment of the checked programs: only this driver, a fresh program cache, no DVANET_*
# override from the caller (the paths are chosen by the steps below).
for v in $(compgen -e DVANET_); do unset "$v"; done
export DVANET_CL_CACHE_DIR=${CACHE:-$OUT/cl-cache}
export HOME=${HOME:-${CACHE:-$OUT}/home}   # PoCL keeps its kernel cache under HOME
tool mkdir -p "$DVANET_CL_CACHE_DIR" "$HOME"

# ---- 1. the driver
CANDIDATES=() FOUND_BY=""
add_cand() { local c; for c in "${CANDIDATES[@]}"; do [ "$c" = "$1" ] && return; done; CANDIDATES+=("$1"); }
if [ -n "$ICD" ]; then
  FOUND_BY="--icd"
else
  shopt -s nullglob
  dirs=(/usr/local/nvidia/lib64 /usr/local/nvidia/lib /usr/lib/x86_64-linux-gnu /usr/lib64 /usr/lib /lib64
        /lib/x86_64-linux-gnu /usr/local/cuda/compat /usr/local/cuda/lib64 /usr/lib/x86_64-linux-gnu/nvidia/current)
  IFS=: read -r -a ldp <<< "${LD_LIBRARY_PATH:-}"
  for d in "${ldp[@]}" "${dirs[@]}"; do
    [ -n "$d" ] || continue
    for f in "$d"/libnvidia-opencl.so.1 "$d"/libnvidia-opencl.so.[0-9]*; do [ -f "$f" ] && add_cand "$f"; done
  done
  for lc in /sbin/ldconfig /usr/sbin/ldconfig /sbin/ldconfig.real; do
    [ -x "$lc" ] || continue
    while read -r line; do
      p=${line##* => }
      [[ $line == libnvidia-opencl.so* && -f $p ]] && add_cand "$p"
    done < <(tool timeout 20 "$lc" -p 2>/dev/null)
    break
  done
  for icdf in /etc/OpenCL/vendors/*.icd; do
    read -r l < "$icdf"
    [[ $l == *nvidia* ]] || continue
    [[ $l == /* ]] && [ -f "$l" ] && add_cand "$l"
    for d in "${dirs[@]}"; do [ -f "$d/$l" ] && add_cand "$d/$l"; done
  done
  if [ ${#CANDIDATES[@]} -eq 0 ] && command -v find >/dev/null; then
    while IFS= read -r f; do add_cand "$f"; done < <(tool timeout 30 find / -xdev -maxdepth 7 -name 'libnvidia-opencl.so*' -type f 2>/dev/null)
  fi
  shopt -u nullglob
  [ ${#CANDIDATES[@]} -gt 0 ] && ICD=${CANDIDATES[0]} FOUND_BY="search"
fi
ICD_DIR=${ICD%/*}
LIBPATH="$B/lib${ICD:+:$ICD_DIR}"   # the bundle first (glibc, libOpenCL), then the driver's folder
[ -n "$ICD" ] && printf '%s\n' "$ICD" > "$OUT/icd.d/dvanet-check.icd"
export OCL_ICD_VENDORS="$OUT/icd.d"
log "device_check.sh: bundle $B, output $OUT, driver ${ICD:-NONE FOUND} ($FOUND_BY)"

host_info() {
  local os="" k="" smi=""
  [ -r /etc/os-release ] && while IFS= read -r l; do [[ $l == PRETTY_NAME=* ]] && os=${l#PRETTY_NAME=} && os=${os//\"/}; done < /etc/os-release
  [ -r /proc/version ] && read -r k < /proc/version
  command -v nvidia-smi >/dev/null && smi=$(tool timeout 20 nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1)
  printf '{"os":"%s","kernel":"%s","nvidia_smi":"%s"}' "$(jesc "$os")" "$(jesc "$k")" "$(jesc "$smi")"
}
HOST=$(host_info)
MANIFEST=""
[ -r "$B/MANIFEST.json" ] && MANIFEST=$(<"$B/MANIFEST.json")
CANDS_JSON=""
for c in "${CANDIDATES[@]}"; do CANDS_JSON+="${CANDS_JSON:+,}\"$(jesc "$c")\""; done
STEPS=() NPASS=0 NFAIL=0 NSKIP=0 FAILED=""

write_json() {
  local s="" i
  for i in "${STEPS[@]}"; do s+="${s:+,}$i"; done
  printf '{"tool":"bench/device_check.sh","bundle":%s,"host":%s,"driver":{"icd":"%s","found_by":"%s","candidates":[%s]},"options":{"device":%s,"sizes":"%s","maxdisp":%s,"warmup":%s,"reps":%s,"budget_s":%s},"steps":[%s],"summary":{"steps":%s,"passed":%s,"failed":%s,"skipped":%s,"failed_steps":"%s","elapsed_s":%s,"complete":%s}}\n' \
    "${MANIFEST:-null}" "$HOST" "$(jesc "$ICD")" "$FOUND_BY" "$CANDS_JSON" "$DEVICE" "$SIZES" "$MAXDISP" "$WARMUP" \
    "$REPS" "$BUDGET" "$s" "${#STEPS[@]}" "$NPASS" "$NFAIL" "$NSKIP" "${FAILED# }" "$(elapsed)" "${1:-false}" > "$JSON.tmp" &&
    tool mv -f "$JSON.tmp" "$JSON"
}

# run_step NAME MAX_SECONDS MAP [device_check arguments...]: MAP is DVANET_CONV3D_MAP ("" = unset).
run_step() {
  local name=$1 max=$2 map=$3 left t rc t1 res err
  shift 3
  left=$(( BUDGET - $(elapsed) - 5 ))
  t=$(( max < left ? max : left ))
  if [ -z "$ICD" ] || [ $t -lt 5 ]; then
    local why=$([ -z "$ICD" ] && echo "no OpenCL driver found" || echo "budget of ${BUDGET} s spent")
    log "-- $name: skipped ($why)"
    STEPS+=("{\"name\":\"$name\",\"skipped\":true,\"why\":\"$why\",\"result\":null}")
    NSKIP=$((NSKIP + 1)); FAILED+=" $name"; write_json; return
  fi
  log "-- $name (timeout ${t} s${map:+, DVANET_CONV3D_MAP=$map})"
  t1=$EPOCHREALTIME
  ( [ -n "$map" ] && export DVANET_CONV3D_MAP=$map
    tool timeout -k 5 "$t" "$LD" --library-path "$LIBPATH" "$B/bin/device_check" "$@" --device "$DEVICE" \
      --label "$name" --json "$OUT/steps/$name.json" ) > "$OUT/steps/$name.err" 2>&1
  rc=$?
  local dt=$(( (${EPOCHREALTIME/./} - ${t1/./}) / 1000 ))
  tee_log < "$OUT/steps/$name.err"
  res=null; [ -s "$OUT/steps/$name.json" ] && res=$(<"$OUT/steps/$name.json")
  err=""; if [ $rc -ne 0 ]; then local L; mapfile -t L < "$OUT/steps/$name.err"; err=${L[*]: -3}; fi
  STEPS+=("{\"name\":\"$name\",\"rc\":$rc,\"timed_out\":$([ $rc -eq 124 ] || [ $rc -eq 137 ] && echo true || echo false),\"timeout_s\":$t,\"ms\":$dt,\"conv3d_map\":\"$map\",\"error\":\"$(jesc "$err")\",\"result\":$res}")
  if [ $rc -eq 0 ]; then NPASS=$((NPASS + 1)); log "   ok (${dt} ms)"; else NFAIL=$((NFAIL + 1)); FAILED+=" $name"; log "   FAILED rc=$rc (${dt} ms)"; fi
  write_json
}

D="$B/data"
PATHS=("auto||" "direct-rows|rows|--conv3d direct" "direct-linear|linear|--conv3d direct"
       "winograd2|linear|--conv3d winograd --winograd-m 2" "winograd4|linear|--winograd-m 4"
       "clblast3d|linear|--conv3d clblast" "clblast2d|linear|--conv2d clblast" "fp16||--precision fp16")
run_step list 30 "" list
for p in "${PATHS[@]}"; do
  IFS='|' read -r pname map args <<< "$p"
  # shellcheck disable=SC2086
  # fp16 storage has its own limits: measured on the official fixture's weights (logits up to ~120)
  # mean 0.075 / max 2.86 px on PoCL, 0.080 / 4.21 on Intel's CPU runtime (README "Precision").
  lim=""; [ "$pname" = fp16 ] && lim="--mean-limit 0.16 --max-limit 8.5"
  run_step "parity-$pname" 60 "$map" parity --dir "$D/official" $args $lim
done
run_step self-test-linear 180 linear self-test --weights "$D/dvanet_synth.safetensors"
run_step self-test-rows 180 rows self-test --weights "$D/dvanet_synth.safetensors"
first=1
for size in $SIZES; do
  for p in "${PATHS[@]}"; do
    IFS='|' read -r pname map args <<< "$p"
    # shellcheck disable=SC2086
    run_step "bench-$size-$pname" 90 "$map" bench --weights "$D/dvanet_synth.safetensors" --size "$size" \
      --maxdisp "$MAXDISP" --warmup "$WARMUP" --reps "$REPS" $args
  done
  if [ $first = 1 ] && [ $PROFILE = 1 ]; then
    run_step "profile-$size-auto" 60 "" bench --weights "$D/dvanet_synth.safetensors" --size "$size" \
      --maxdisp "$MAXDISP" --warmup 1 --reps 1 --profile
  fi
  first=0
done
write_json true
log "device_check.sh: ${#STEPS[@]} steps, $NPASS passed, $NFAIL failed, $NSKIP skipped in $(elapsed) s; $JSON"
[ $NFAIL -eq 0 ] && [ $NSKIP -eq 0 ]
