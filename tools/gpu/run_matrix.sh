#!/usr/bin/env bash
# The GPU compiler matrix, no GPU needed: plan the network under every GPU device profile
# (`dvanet_cl --plan PROFILE --dump-programs DIR`, src/runtime/device_profiles.cpp) at fp32 and fp16,
# so that every program that GPU's run would build, with the -D options it would build it with, is
# written out (nothing is built or run here: the plan is made by the launchers themselves, and
# tests/test_network.cpp checks that it equals, launch by launch, what a run under the profile
# enqueues); then compile them all with NVIDIA's, AMD's and Intel's compilers
# (tools/gpu/compile_matrix.py) and fail on an error or an unexpected spill.
#
#   tools/gpu/run_matrix.sh [BUILD_DIR] [--docs]      (default build; --docs rewrites docs/gpu.md's table)
#
# Outputs: BUILD_DIR/gpu-matrix/{dumps/PROFILE-PRECISION/, matrix.json, matrix.md}.
# Tools: clang-15 + libclc-15 (Debian), ptxas ($PTXAS, else on PATH: the CUDA toolkit, or PyPI's
# nvidia-cuda-nvcc-cu12 wheel unpacked under BUILD_DIR/gpu-tools), ocloc (Debian's intel-opencl-icd:
# unpacked here under BUILD_DIR/gpu-tools/intel with apt-get download, never installed, so that no
# Intel ICD is registered on the machine that runs the OpenCL tests).
set -euo pipefail
cd "$(dirname "$0")/../.."
build=build
docs=""
for a in "$@"; do
  case "$a" in
    --docs) docs="--docs docs/gpu.md" ;;
    -*) echo "run_matrix: unknown option $a" >&2; exit 2 ;;
    *) build="$a" ;;
  esac
done
[ -x "$build/dvanet_cl" ] || { echo "run_matrix: $build/dvanet_cl not built" >&2; exit 1; }
out="$build/gpu-matrix"
tools="$build/gpu-tools"
mkdir -p "$tools/bin"

# ocloc, from the .deb files of intel-opencl-icd and its compiler libraries, unpacked (not installed).
if ! command -v ocloc >/dev/null 2>&1 && [ ! -x "$tools/bin/ocloc" ]; then
  mkdir -p "$tools/intel"
  (cd "$tools/intel" && rm -f ./*.deb &&
    apt-get download intel-opencl-icd libigdgmm12 libigc1 libigdfcl1 libllvmspirvlib14 libopencl-clang14 \
      >/dev/null 2>download.log) ||
    { echo "run_matrix: apt-get download of intel-opencl-icd failed (see $tools/intel/download.log; apt-get update first)" >&2; exit 1; }
  for f in "$tools"/intel/*.deb; do dpkg-deb -x "$f" "$tools/intel/x"; done
  lib="$(cd "$tools/intel/x/usr/lib/x86_64-linux-gnu" && pwd)"
  cat > "$tools/bin/ocloc" <<EOF
#!/bin/sh
LD_LIBRARY_PATH=$lib:$lib/intel-opencl\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH} exec $(cd "$tools/intel/x/usr/bin" && pwd)/ocloc "\$@"
EOF
  chmod +x "$tools/bin/ocloc"
fi
export PATH="$PATH:$(cd "$tools/bin" && pwd)"

# One plan per GPU profile and precision of a pair of the example's size (128x256) at maxdisp 192
# (the official model's range), at full scale: the -D options depend on the device, the precision,
# the layer's shape (channels, kernel, stride) and the disparity range at each scale, not on the
# image size, so it lists what a large pair would build (a --scale run would not: the regression's
# plane count follows maxdisp x scale).
rm -rf "$out/dumps"
mkdir -p "$out/dumps"
dumps=()
for prof in nvidia-h100 nvidia-rtx4090 amd-mi250 amd-rx7900 intel-arc-a770 arm-mali-g710; do
  for prec in fp32 fp16; do
    d="$out/dumps/$prof-$prec"
    t0=$SECONDS
    "$build/dvanet_cl" -q --plan "$prof" --size 128x256 --maxdisp 192 --precision "$prec" --dump-programs "$d" ||
      { echo "run_matrix: the $prof $prec plan failed" >&2; exit 1; }
    [ -f "$d/plan.json" ] || { echo "run_matrix: the $prof $prec plan wrote no $d/plan.json" >&2; exit 1; }
    echo "run_matrix: $prof $prec: $(ls "$d" | grep -c '\.cl$') programs dumped ($((SECONDS - t0)) s)"
    dumps+=("$d")
  done
done
# shellcheck disable=SC2086
/usr/bin/python3 tools/gpu/compile_matrix.py --selftest "${dumps[@]}" --ptxas-root "$tools" \
  --json "$out/matrix.json" --markdown "$out/matrix.md" $docs
