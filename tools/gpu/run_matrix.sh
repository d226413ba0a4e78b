#!/usr/bin/env bash
# The GPU compiler matrix, no GPU needed: run the network once under every GPU device profile
# (DVANET_DEVICE_PROFILE, src/runtime/device_profiles.cpp) at fp32 and fp16 on this machine's OpenCL
# device with DVANET_DUMP_PROGRAMS, so that every program the plan would build for that GPU, with the
# -D options it would build it with, is written out; then compile them all with NVIDIA's, AMD's and
# Intel's compilers (tools/gpu/compile_matrix.py) and fail on an error or an unexpected spill.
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

# One run per GPU profile and precision of the example pair (256x128 a view) at maxdisp 192 (the
# official model's range), at full scale: the -D options depend on the device, the precision, the
# layer's shape (channels, kernel, stride) and the disparity range at each scale, not on the image
# size, so it builds what a large pair would (a --scale run would not: the regression's plane count
# follows maxdisp x scale).
rm -rf "$out/dumps"
mkdir -p "$out/dumps"
dumps=()
for prof in nvidia-h100 nvidia-rtx4090 amd-mi250 amd-rx7900 intel-arc-a770 arm-mali-g710; do
  for prec in fp32 fp16; do
    d="$out/dumps/$prof-$prec"
    t0=$SECONDS
    DVANET_DEVICE_PROFILE=$prof DVANET_DUMP_PROGRAMS="$d" "$build/dvanet_cl" -q --device 0 --maxdisp 192 \
      --precision "$prec" --no-color -o "$out/run" examples/motorcycle_pair.png ||
      { echo "run_matrix: the $prof $prec run failed" >&2; exit 1; }
    [ -f "$d/plan.json" ] || { echo "run_matrix: the $prof $prec run wrote no $d/plan.json" >&2; exit 1; }
    echo "run_matrix: $prof $prec: $(ls "$d" | grep -c '\.cl$') programs dumped ($((SECONDS - t0)) s)"
    dumps+=("$d")
  done
done
rm -rf "$out/run"
# shellcheck disable=SC2086
/usr/bin/python3 tools/gpu/compile_matrix.py --selftest "${dumps[@]}" --ptxas-root "$tools" \
  --json "$out/matrix.json" --markdown "$out/matrix.md" $docs
