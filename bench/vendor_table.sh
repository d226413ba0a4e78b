#!/bin/bash
# The per-vendor table of issue 12 (bench/RESULTS.md): default / tuned / fp16 time per pair at
# 256x512/192 (two alternating rounds, median of 3 after a warm-up) and time + peak device memory at
# 384x1248/192, on device 0 (PoCL) and device 1 (Intel's CPU runtime, made visible by INTEL_ENV, the
# file tools/intel_ocl.sh prints). Each device is tuned first (dvanet_tune --out OUT/tune_N.txt).
#   INTEL_ENV=/path/intel_env.sh OUT=/tmp bench/vendor_table.sh
set -u
cd "$(dirname "$0")/.."
OUT=${OUT:-/tmp}
W=tests/data/e2e/official/weights.ckpt
[ -n "${INTEL_ENV:-}" ] && source "$INTEL_ENV"
date -u; python3 tools/bench/cpu_kind.py; uptime
for dev in 0 1; do
  s=$SECONDS; ./build/dvanet_tune --device $dev --runs 3 --out $OUT/tune_$dev.txt > $OUT/tune_$dev.log 2>&1; echo "tune dev $dev rc=$? $((SECONDS - s)) s"
done
for round in 1 2; do for dev in 0 1; do for cfg in default tuned fp16; do
  case $cfg in
    default) t=off; p=fp32 ;;
    tuned) t=$OUT/tune_$dev.txt; p=fp32 ;;
    fp16) t=off; p=fp16 ;;
  esac
  echo -n "round $round dev $dev $cfg: "
  DVANET_TUNING=$t timeout 300 ./build/dvanet_bench --device $dev --weights $W --size 256x512:192 --runs 3 --precision $p 2>&1 | grep -o "median [0-9.]* ms.*MiB" | sed 's/over.*memory/peak/'
done; done; done
for dev in 0 1; do for p in fp32 fp16; do
  echo -n "384x1248 dev $dev $p: "
  DVANET_TUNING=off timeout 300 ./build/dvanet_bench --device $dev --weights $W --size 384x1248:192 --runs 1 --precision $p 2>&1 | grep -o "median [0-9.]* ms.*MiB" | sed 's/over.*memory/peak/'
done; done
uptime; date -u
