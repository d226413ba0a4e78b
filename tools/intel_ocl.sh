#!/usr/bin/env bash
# Installs Intel's OpenCL CPU runtime from PyPI into DIR (default build/intel-ocl) and prints the
# environment that makes it visible beside the system's OpenCL drivers:
#
#   eval "$(tools/intel_ocl.sh build/intel-ocl)"     # then: build/dvanet_cl --list-devices
#
# What it does (idempotent; nothing outside DIR is changed):
#   1. a venv DIR/venv with intel-opencl-rt and intel-cmplr-lib-rt (libsvml, libimf, libirng) and
#      tbb 2023 (about 830 MB installed);
#   2. DIR/vendors/: an ICD file naming DIR/venv/lib/libintelocl.so by its absolute path, next to
#      copies of the system's ICD files (/etc/OpenCL/vendors/*.icd), so that OCL_ICD_VENDORS=DIR/vendors
#      shows every driver, not only Intel's;
#   3. DIR/shim/libtbb.so.12 -> Intel's TBB. Needed because a process that links OpenCV (dvanet_cl
#      does) has already loaded Debian's older libtbb.so.12 when the ICD loader opens libintelocl.so,
#      which then fails to load and the Intel platform silently disappears from the device list
#      (seen with intel-opencl-rt 2026.2 and Debian 12's libtbb12 2021.8). LD_LIBRARY_PATH=DIR/shim
#      makes the whole process use Intel's TBB, which OpenCV accepts (same soname, newer version).
set -euo pipefail
dir="${1:-build/intel-ocl}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
py="${PYTHON:-python3}"
if [ ! -x "$dir/venv/bin/pip" ]; then
  "$py" -m venv "$dir/venv" >&2
fi
if [ ! -f "$dir/venv/lib/libintelocl.so" ] || [ ! -f "$dir/venv/lib/libsvml.so" ]; then
  "$dir/venv/bin/pip" install -q --disable-pip-version-check intel-opencl-rt intel-cmplr-lib-rt >&2
fi
lib="$dir/venv/lib/libintelocl.so"
[ -f "$lib" ] || { echo "intel_ocl.sh: $lib missing after the install" >&2; exit 1; }
mkdir -p "$dir/vendors" "$dir/shim"
rm -f "$dir/vendors/"*.icd
echo "$lib" > "$dir/vendors/intel-cpu.icd"
for f in /etc/OpenCL/vendors/*.icd; do
  [ -f "$f" ] && cp "$f" "$dir/vendors/"
done
ln -sf "$dir/venv/lib/libtbb.so.12" "$dir/shim/libtbb.so.12"
echo "export OCL_ICD_VENDORS='$dir/vendors'"
echo "export LD_LIBRARY_PATH='$dir/shim'\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}"
