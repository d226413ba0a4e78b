#!/usr/bin/env bash
# Builds the self-contained GPU check bundle of issue 12 (point 6):
#
#   bench/make_device_bundle.sh OUT_DIR [BUILD_DIR]     (BUILD_DIR default: build)
#
# writes OUT_DIR/dvanet-device-check/ and OUT_DIR/dvanet-device-check.tar.gz (the file to copy;
# refused when 60 MiB or more):
#   device_check.sh       the check (bench/device_check.sh; run it on the target machine)
#   bin/device_check      bench/device_check.cpp: links only the public libdvanet, reads no images
#   bin/{bash,timeout,mkdir,mv}   the few tools the script needs, so the host needs none
#   lib/                  the ldd closure of all of them: libdvanet, CLBlast, the ICD loader
#                         libOpenCL.so.1 (ocl-icd), OpenCV core/imgproc/calib3d and theirs,
#                         libstdc++, and glibc itself (ld-linux-x86-64.so.2, libc, libm, plus
#                         libdl, libpthread, librt for the GPU driver that is loaded into the process)
#   data/                 the bundled model and its self-test fixture; data/official/: the official
#                         fixture's weights, inputs (.npy) and float64 answer
#   MANIFEST.json         commit, date, glibc, sizes; SHA256SUMS
# Every program of the bundle runs through lib/ld-linux-x86-64.so.2 --library-path lib, so the
# host's glibc (possibly older than Debian 12's 2.36) is never used.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:?usage: bench/make_device_bundle.sh OUT_DIR [BUILD_DIR]}
BUILD=${2:-build}
LIMIT=$((60 * 1024 * 1024))
[ -f "$BUILD/CMakeCache.txt" ] || { echo "make_device_bundle.sh: $BUILD: not a CMake build folder (cmake -S . -B $BUILD first)" >&2; exit 2; }
cmake --build "$BUILD" --target device_check -j2 >/dev/null

NAME=dvanet-device-check
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
STAGE=$(mktemp -d "$OUT/.$NAME.tmp.XXXXXX")
trap 'rm -rf "$STAGE"' EXIT
R="$STAGE/$NAME"
mkdir -p "$R/bin" "$R/lib" "$R/data/official"

# The programs; the tools come from the PATH of this machine.
install -m 755 "$BUILD/device_check" "$R/bin/device_check"
strip --strip-unneeded "$R/bin/device_check"
for t in bash timeout mkdir mv; do install -m 755 "$(command -v $t)" "$R/bin/$t"; done
# Libraries that the driver (dlopen'ed into the process) needs from glibc besides the closure:
# from the same glibc as the bundled loader, never the host's.
GLIBC_DIR=$(dirname "$(ldd "$R/bin/bash" | awk '$1 == "libc.so.6" {print $3}')")
extra=()
for l in libdl.so.2 libpthread.so.0 librt.so.1; do [ -e "$GLIBC_DIR/$l" ] && extra+=("$GLIBC_DIR/$l"); done

# The ldd closure of every program and library (ldd resolves recursively); each copied under the
# name the loader looks for (its SONAME as ldd prints it).
copy_closure() {
  ldd "$1" | while read -r a b c _; do
    case "$a" in linux-vdso.so.*) continue ;; esac
    if [ "$b" = "=>" ]; then
      [ "$c" = "not" ] && { echo "make_device_bundle.sh: $1 needs $a, which is not found" >&2; exit 1; }
      [ -e "$R/lib/$a" ] || cp -L "$c" "$R/lib/$a"
    elif [[ "$a" == /*ld-linux* ]]; then
      [ -e "$R/lib/ld-linux-x86-64.so.2" ] || cp -L "$a" "$R/lib/ld-linux-x86-64.so.2"
    fi
  done
}
libdvanet=$(ldd "$R/bin/device_check" | awk '$1 ~ /^libdvanet/ {print $3}')
case "$libdvanet" in "$PWD/$BUILD"/*|"$(cd "$BUILD" && pwd)"/*) ;; *) echo "make_device_bundle.sh: device_check resolves libdvanet to '$libdvanet', not to $BUILD" >&2; exit 1 ;; esac
for f in "$R"/bin/* "${extra[@]}"; do copy_closure "$f"; done
for f in "${extra[@]}"; do cp -L "$f" "$R/lib/"; done
chmod 644 "$R"/lib/*
chmod 755 "$R/lib/ld-linux-x86-64.so.2"
strip --strip-unneeded "$R"/lib/libdvanet.so.[0-9]*

# The fixtures: the self-test one next to its weights (dvanet::self_test finds it there), the
# official one as the parity step reads it.
cp models/dvanet_synth.safetensors models/dvanet_synth.selftest.bin "$R/data/"
for f in weights.ckpt input_left.npy input_right.npy disparity_fp64.npy case.txt; do
  cp "tests/data/e2e/official/$f" "$R/data/official/"
done
install -m 755 bench/device_check.sh "$R/device_check.sh"

# Check: the bundle's own loader runs every program with nothing but lib/ (no host library).
for p in "$R"/bin/*; do
  out=$("$R/lib/ld-linux-x86-64.so.2" --library-path "$R/lib" --list "$p")
  if grep -v -e "$R/lib/" -e linux-vdso <<< "$out" | grep -q .; then
    echo "make_device_bundle.sh: $p loads something outside the bundle:" >&2; echo "$out" >&2; exit 1
  fi
done
"$R/lib/ld-linux-x86-64.so.2" --library-path "$R/lib" "$R/bin/device_check" --help >/dev/null

glibc=$("$R/lib/ld-linux-x86-64.so.2" --version | head -1)
(cd "$R" && find . -type f ! -name SHA256SUMS -print0 | sort -z | xargs -0 sha256sum > SHA256SUMS)
bytes=$(du -sb "$R" | cut -f1)
cat > "$R/MANIFEST.json" <<EOF
{"name":"$NAME","commit":"$(git rev-parse --short HEAD 2>/dev/null || echo unknown)$(git diff --quiet HEAD 2>/dev/null || echo +dirty)","built":"$(date -u +%Y-%m-%dT%H:%M:%SZ)","built_on":"$(. /etc/os-release && echo "$PRETTY_NAME")","glibc":"$glibc","libraries":$(ls "$R/lib" | wc -l),"bytes":$bytes}
EOF
rm -rf "$OUT/$NAME" "$OUT/$NAME.tar.gz"
tar -C "$STAGE" -czf "$STAGE/$NAME.tar.gz" "$NAME"
tbytes=$(stat -c %s "$STAGE/$NAME.tar.gz")
mv "$R" "$OUT/$NAME"
mv "$STAGE/$NAME.tar.gz" "$OUT/$NAME.tar.gz"
echo "make_device_bundle.sh: $OUT/$NAME ($(ls "$OUT/$NAME/lib" | wc -l) libraries, $((bytes / 1048576)) MiB unpacked), $OUT/$NAME.tar.gz ($((tbytes / 1048576)) MiB, $tbytes bytes)"
if [ "$tbytes" -ge "$LIMIT" ]; then
  echo "make_device_bundle.sh: the archive is $tbytes bytes, not under 60 MiB" >&2
  exit 1
fi
