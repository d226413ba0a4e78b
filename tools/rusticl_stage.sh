#!/usr/bin/env bash
# CI stage 1f: a third OpenCL implementation, Mesa's rusticl on llvmpipe (tools/rusticl.sh: unpacked,
# never installed, the only platform of these processes). It compiles through SPIR-V and NIR as GPU
# drivers do, and narrows kernels that hold barriers to 32 work-items, which the launchers must
# handle (the Winograd kernels are rebuilt for the narrower group; the plan asks the driver too).
# It is slow, so a CI-sized subset runs, each with the PoCL parity bars:
#   * the kernel suite on small shapes (test_kernels_small) under the default plan (device class
#     cpu) and under the nvidia-h100 and amd-mi250 profiles (every op's GPU form and work-groups);
#   * the network on the smallest end-to-end fixture (mask_both_96x96, 96x96 at maxdisp 64), with its
#     plan == run check, under the nvidia-h100 profile (under amd-mi250 too it passed, 565 s on the
#     loaded 2-core AMD EPYC, against 543 s for nvidia-h100: left out for CI time; the kernels run
#     under both).
# Each run must pass exactly its number of test cases (tests/run_doctest.sh).
#
#   tools/rusticl_stage.sh BUILD_DIR
set -euo pipefail
build="${1:?usage: $0 BUILD_DIR}"
here="$(cd "$(dirname "$0")/.." && pwd)"
eval "$("$here/tools/rusticl.sh" "$build/rusticl")"
"$build/dvanet_cl" --list-devices | grep -q "rusticl" || { echo "rusticl_stage: rusticl is not visible" >&2; exit 1; }
export DVANET_TEST_DEVICE=rusticl DVANET_TUNING=off DVANET_CL_CACHE_DIR="$build/rusticl/cache"
mkdir -p "$DVANET_CL_CACHE_DIR"
run() {  # run NAME PROFILE NCASES BINARY [DOCTEST ARGS]
  local name=$1 profile=$2 n=$3 bin=$4 t=$SECONDS
  shift 4
  echo "== rusticl: $name (profile ${profile:-none})"
  DVANET_DEVICE_PROFILE="$profile" "$here/tests/run_doctest.sh" "$n" "$build/$bin" ::: "$@" ||
    { echo "rusticl_stage: $name (profile ${profile:-none}) failed" >&2; exit 1; }
  echo "== rusticl: $name (profile ${profile:-none}) passed in $((SECONDS - t)) s"
}
run kernels_small "" 18 test_kernels_small
run kernels_small nvidia-h100 18 test_kernels_small
run kernels_small amd-mi250 18 test_kernels_small
export DVANET_TEST_E2E_CASES=mask_both_96x96
run network_e2e nvidia-h100 1 test_network "--test-case=end-to-end cases*"
echo "rusticl_stage: 4 runs passed"
