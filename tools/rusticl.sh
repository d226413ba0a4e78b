#!/usr/bin/env bash
# Unpacks Mesa's rusticl OpenCL implementation (Debian's mesa-opencl-icd) into DIR (default
# build/rusticl) and prints the environment that makes it the only OpenCL platform of a process:
#
#   eval "$(tools/rusticl.sh build/rusticl)"     # then: build/dvanet_cl --list-devices
#
# rusticl compiles OpenCL C through SPIR-V and NIR, as GPU drivers do, and runs it on llvmpipe (the
# CPU; RUSTICL_ENABLE=swrast). Nothing outside DIR is changed: the package is fetched with
# `apt-get download` and unpacked, never installed, so its ICD files never reach /etc/OpenCL/vendors
# and the device order of every other process stays as it was. Its libraries must be installed
# (.ci/run's package list: libclc-15 libclang-cpp15 libllvmspirvlib15 libdrm-amdgpu1 libdrm-nouveau2
# libdrm-radeon1 libsensors5). Idempotent.
set -euo pipefail
dir="${1:-build/rusticl}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
lib="$dir/x/usr/lib/x86_64-linux-gnu/libRusticlOpenCL.so.1"
if [ ! -f "$lib" ]; then
  (cd "$dir" && rm -f mesa-opencl-icd_*.deb && apt-get download mesa-opencl-icd >download.log 2>&1) ||
    { echo "rusticl.sh: apt-get download mesa-opencl-icd failed (see $dir/download.log; apt-get update first)" >&2; exit 1; }
  dpkg-deb -x "$dir"/mesa-opencl-icd_*.deb "$dir/x"
fi
[ -f "$lib" ] || { echo "rusticl.sh: $lib missing after unpacking mesa-opencl-icd" >&2; exit 1; }
mkdir -p "$dir/vendors"
rm -f "$dir/vendors/"*.icd
echo "$lib" > "$dir/vendors/rusticl.icd"
echo "export OCL_ICD_VENDORS='$dir/vendors'"
echo "export RUSTICL_ENABLE=swrast"
# Mesa's own shader cache (~/.cache/mesa_shader_cache by default) kept in DIR, beside the library's
# program cache, so that a run's compile time does not depend on what earlier runs left in $HOME.
mkdir -p "$dir/mesa-cache"
echo "export MESA_SHADER_CACHE_DIR='$dir/mesa-cache'"
