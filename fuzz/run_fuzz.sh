#!/usr/bin/env bash
# Builds and runs one libFuzzer target:  fuzz/run_fuzz.sh TARGET SECONDS [extra libFuzzer args]
#   TARGET: ckpt | pickle | safetensors | pfm | image | calib | stereo_calib   (or fuzz_<name>)
# Seeds come from fuzz/corpus/<name>/ (small real files, committed); the growing corpus lives in
# build-fuzz/corpus/<name>/ and crashes in build-fuzz/crashes/<name>/, so the source tree is not
# touched. Every crash found belongs as a regression test in tests/ (see fuzz/README.md).
# Environment: BUILD_DIR (default build-fuzz), JOBS (build parallelism, default 2), NICE (default 10).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 2 ]; then
  echo "usage: $0 TARGET SECONDS [libFuzzer args...]" >&2
  exit 2
fi
name=${1#fuzz_}
secs=$2
shift 2
target=fuzz_$name
[ -f "fuzz/$target.cpp" ] || { echo "$0: no fuzz/$target.cpp" >&2; exit 2; }
bdir=${BUILD_DIR:-build-fuzz}
jobs=${JOBS:-2}
nicev=${NICE:-10}

if [ ! -f "$bdir/CMakeCache.txt" ]; then
  CC=clang CXX=clang++ cmake -S . -B "$bdir" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DDVANET_FUZZ=ON -DDVANET_BUILD_TESTS=OFF >/dev/null
fi
nice -n "$nicev" cmake --build "$bdir" --target "$target" -j"$jobs" >/dev/null

corpus="$bdir/corpus/$name"
crashes="$bdir/crashes/$name"
mkdir -p "$corpus" "$crashes"
[ -d "fuzz/corpus/$name" ] && cp -n fuzz/corpus/"$name"/* "$corpus"/ 2>/dev/null || true

# Leak detection stays on: these targets load no OpenCL driver. An allocation above 1 GiB or an
# input running 10 s is a finding too.
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:symbolize=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}
dict=()
[ -f "fuzz/$name.dict" ] && dict=(-dict="fuzz/$name.dict")
echo "== $target for ${secs}s (corpus $corpus, crashes $crashes)"
exec nice -n "$nicev" "$bdir/fuzz/$target" "$corpus" "${dict[@]}" -max_total_time="$secs" -timeout=10 \
  -rss_limit_mb=2048 -malloc_limit_mb=1024 -print_final_stats=1 -artifact_prefix="$crashes/" "$@"
