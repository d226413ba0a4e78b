#!/usr/bin/env bash
# check_install.sh BUILD_DIR: the install tree of a configured and built BUILD_DIR is complete,
# relocatable and usable by a consumer (issue 14):
#   1. cmake --install into a temporary prefix, then the prefix is MOVED elsewhere;
#   2. the tree holds bin/, lib/libdvanet.so.<major> (libdvanet.a for a -DBUILD_SHARED_LIBS=OFF
#      build), include/dvanet/, lib/cmake/dvanet/,
#      lib/pkgconfig/dvanet.pc, share/dvanet-cl/{models,examples}; no installed file names the
#      original prefix; the public headers include no OpenCL, CLBlast, OpenCV or Eigen header and
#      each compiles alone with only the prefix's include/;
#   3. the exported symbols are the public API only (check_exports.sh; shared builds);
#   4. find_package(dvanet X.Y) accepts the same major version at or below the installed one only;
#      examples/consumer is built against the moved prefix with CMAKE_PREFIX_PATH (find_package)
#      and again with pkg-config, and both are run on the committed end-to-end fixture
#      tests/data/e2e/official (the original checkpoint, maxdisp 64); the disparity is compared with
#      the fixture's float64 answer within tests/test_network.cpp's bars for that case
#      (mean 1.3e-3, max 0.046, |bias| 2.4e-5 px);
#   5. the moved prefix's dvanet_cl takes the moved bundled model (dvanet_cl --info) and runs the
#      bundled example with no -w.
# Environment: DVANET_PKG_DEVICE (OpenCL device index, default 0), DVANET_PYTHON (default
# /usr/bin/python3, with numpy and cv2). Exit 0 = pass; any failure prints one line and exits 1.
set -euo pipefail
build=$(cd "${1:?usage: check_install.sh BUILD_DIR}" && pwd)
src=$(cd "$(dirname "$0")/../.." && pwd)
dev=${DVANET_PKG_DEVICE:-0}
py=${DVANET_PYTHON:-/usr/bin/python3}
fail() { echo "check_install: $*" >&2; exit 1; }
# loads EXE LIB: EXE's dynamic loader resolves LIB's SONAME to the file LIB (symlinks resolved).
loads() { [ "$(readlink -f "$(ldd "$1" | awk -v n="$(basename "$2")" '$1 == n {print $3}')")" = "$(readlink -f "$2")" ]; }
tmp=$(mktemp -d /tmp/dvanet-install.XXXXXX)
trap 'rm -rf "$tmp"' EXIT

# 1. Install, then move.
cmake --install "$build" --prefix "$tmp/first" >"$tmp/install.log" || { cat "$tmp/install.log" >&2; fail "cmake --install failed"; }
mkdir -p "$tmp/elsewhere"
mv "$tmp/first" "$tmp/elsewhere/moved"
P="$tmp/elsewhere/moved"
[ ! -e "$tmp/first" ] || fail "the prefix was not moved"

# 2. The tree.
major=$(sed -n 's/^CMAKE_PROJECT_VERSION_MAJOR:STATIC=//p' "$build/CMakeCache.txt")
version=$(sed -n 's/^CMAKE_PROJECT_VERSION:STATIC=//p' "$build/CMakeCache.txt")
shared=$(sed -n 's/^BUILD_SHARED_LIBS:BOOL=//p' "$build/CMakeCache.txt")
case "$shared" in ON|on|1|TRUE|true) shared=1; libs="lib/libdvanet.so.$major lib/libdvanet.so.$version lib/libdvanet.so" ;;
                  *) shared=0; libs="lib/libdvanet.a" ;; esac
# shellcheck disable=SC2086
for f in bin/dvanet_cl bin/dvanet_eval bin/dvanet_convert bin/dvanet_tune $libs \
         include/dvanet/dvanet.hpp include/dvanet/errors.hpp include/dvanet/export.hpp include/dvanet/metrics.hpp \
         include/dvanet/weights.hpp lib/cmake/dvanet/dvanetConfig.cmake lib/cmake/dvanet/dvanetConfigVersion.cmake \
         lib/cmake/dvanet/dvanetTargets.cmake lib/pkgconfig/dvanet.pc share/dvanet-cl/models/dvanet_synth.safetensors \
         share/dvanet-cl/models/MODEL_CARD.md share/dvanet-cl/examples/motorcycle_pair.png \
         share/dvanet-cl/examples/consumer/CMakeLists.txt share/dvanet-cl/examples/consumer/main.cpp; do
  [ -e "$P/$f" ] || fail "the install tree has no $f"
done
cmp -s "$P/share/dvanet-cl/models/dvanet_synth.safetensors" "$src/models/dvanet_synth.safetensors" || fail "the installed model differs from models/"
if grep -rlF "$tmp/first" "$P" >"$tmp/named"; then fail "installed files name the original prefix: $(tr '\n' ' ' <"$tmp/named")"; fi
if grep -nE '#include *[<"](CL/|clblast|opencv|Eigen|eigen3)' "$P"/include/dvanet/*.hpp; then
  fail "a public header includes an OpenCL, CLBlast, OpenCV or Eigen header"
fi
for h in "$P"/include/dvanet/*.hpp; do
  echo "#include <dvanet/$(basename "$h")>" | ${CXX:-c++} -std=c++17 -fsyntax-only -I"$P/include" -x c++ - 2>"$tmp/hdr.log" \
    || { cat "$tmp/hdr.log" >&2; fail "$(basename "$h") does not compile alone with only $P/include"; }
done

# 3. Exports.
if [ "$shared" = 1 ]; then
  "$src/tools/package/check_exports.sh" "$P/lib/libdvanet.so.$major" || fail "exports"
else
  echo "check_install: static build (BUILD_SHARED_LIBS=OFF): libdvanet.a, no exports or SONAME to check"
fi

# 4. The consumer, with find_package and with pkg-config, on the official fixture.
fx="$src/tests/data/e2e/official"
"$py" - "$fx" "$tmp" <<'PY' || fail "cannot convert the fixture to PPM ($py with cv2)"
import sys, cv2
fx, tmp = sys.argv[1], sys.argv[2]
for v in ("left", "right"):
    img = cv2.imread(f"{fx}/{v}.png", cv2.IMREAD_COLOR)
    h, w = img.shape[:2]
    with open(f"{tmp}/{v}.ppm", "wb") as f:
        f.write(b"P6\n%d %d\n255\n" % (w, h) + cv2.cvtColor(img, cv2.COLOR_BGR2RGB).tobytes())
PY
cmake -S "$src/examples/consumer" -B "$tmp/consumer" -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$P" >"$tmp/c.log" 2>&1 \
  && cmake --build "$tmp/consumer" >>"$tmp/c.log" 2>&1 || { cat "$tmp/c.log" >&2; fail "examples/consumer does not build with CMAKE_PREFIX_PATH=$P"; }
grep -q "dvanet_DIR:PATH=$P/lib/cmake/dvanet" "$tmp/consumer/CMakeCache.txt" || fail "find_package(dvanet) did not take $P"
# The compatibility rule (README): find_package(dvanet X.Y) takes this prefix for the same major
# version at or below the installed version only (SameMajorVersion), checked on a project with no
# language (about a second each; C++ for a static build, whose config finds OpenCL, which needs one).
minor=$(sed -n 's/^CMAKE_PROJECT_VERSION_MINOR:STATIC=//p' "$build/CMakeCache.txt")
mkdir -p "$tmp/fp"
printf '%s\n' 'cmake_minimum_required(VERSION 3.16)' "project(fp $([ "$shared" = 1 ] && echo NONE || echo CXX))" 'find_package(dvanet ${WANT} QUIET)' \
  'file(WRITE "${CMAKE_BINARY_DIR}/found.txt" "${dvanet_FOUND}")' >"$tmp/fp/CMakeLists.txt"
for want in "$major.0=1" "$major.$minor=1" "$major.$((minor + 1))=0" "$((major + 1)).0=0" "$((major - 1)).0=0"; do
  rm -rf "$tmp/fp/b"
  cmake -S "$tmp/fp" -B "$tmp/fp/b" -DWANT="${want%=*}" -DCMAKE_PREFIX_PATH="$P" >"$tmp/fp.log" 2>&1 \
    || { cat "$tmp/fp.log" >&2; fail "find_package(dvanet ${want%=*}): the test project does not configure"; }
  case "$(cat "$tmp/fp/b/found.txt")" in 1|TRUE|ON) got=1 ;; *) got=0 ;; esac
  [ "$got" = "${want#*=}" ] || fail "find_package(dvanet ${want%=*}) against $version: found $got, the rule says ${want#*=}"
done
PKG_CONFIG_PATH="$P/lib/pkgconfig" pkg-config --exact-version="$version" dvanet || fail "pkg-config: dvanet $version not found in $P"
# shellcheck disable=SC2046
${CXX:-c++} -std=c++17 -O2 -o "$tmp/consumer_pc" "$src/examples/consumer/main.cpp" \
  $(PKG_CONFIG_PATH="$P/lib/pkgconfig" pkg-config $([ "$shared" = 1 ] || echo --static) --cflags --libs dvanet) -Wl,-rpath,"$P/lib" 2>"$tmp/pc.log" \
  || { cat "$tmp/pc.log" >&2; fail "examples/consumer/main.cpp does not build with pkg-config"; }
for exe in "$tmp/consumer/dvanet_consumer" "$tmp/consumer_pc"; do
  if [ "$shared" = 1 ]; then
    loads "$exe" "$P/lib/libdvanet.so.$major" || fail "$exe does not load $P/lib/libdvanet.so.$major"
  elif ldd "$exe" | grep -q libdvanet; then
    fail "$exe loads a libdvanet.so although the prefix holds the static library"
  fi
  "$exe" "$fx/weights.ckpt" "$tmp/left.ppm" "$tmp/right.ppm" "$tmp/disp.f32" 64 "$dev" || fail "$exe failed on the official fixture"
  "$py" - "$tmp/disp.f32" "$fx/disparity_fp64.npy" <<'PY' || fail "$exe: the disparity is outside the official case's bars"
import sys, numpy as np
a = np.fromfile(sys.argv[1], dtype="<f4").astype(np.float64)
b = np.load(sys.argv[2]).astype(np.float64).reshape(-1)
assert a.size == b.size, f"{a.size} values, expected {b.size}"
assert np.isfinite(a).all(), "non-finite disparity"
d = a - b
mean, mx, bias = np.abs(d).mean(), np.abs(d).max(), d.mean()
# tests/test_network.cpp kBars, case "official": mean 1.3e-3, max 0.046, |bias| 2.4e-5 px
# (measured there 6.62e-4 / 0.0228 / -2.40e-6 on PoCL).
print(f"  vs float64: mean {mean:.3e} max {mx:.3e} bias {bias:.3e} px (bars 1.3e-3 / 0.046 / 2.4e-5)")
sys.exit(0 if mean <= 1.3e-3 and mx <= 0.046 and abs(bias) <= 2.4e-5 else 1)
PY
done

# 5. The moved prefix's dvanet_cl with its own bundled model and example.
[ "$shared" = 0 ] || loads "$P/bin/dvanet_cl" "$P/lib/libdvanet.so.$major" || fail "the moved dvanet_cl does not load $P/lib/libdvanet.so.$major"
"$P/bin/dvanet_cl" --info >"$tmp/info.txt" || fail "dvanet_cl --info failed in the moved prefix"
grep -qE "^weights +$P/share/dvanet-cl/models/dvanet_synth.safetensors$" "$tmp/info.txt" \
  || fail "the moved dvanet_cl does not take the moved prefix's bundled model: $(head -1 "$tmp/info.txt")"
"$P/bin/dvanet_cl" --device "$dev" --maxdisp 64 -q -o "$tmp/out" "$P/share/dvanet-cl/examples/motorcycle_pair.png" \
  || fail "the moved dvanet_cl failed on the bundled example"
for f in motorcycle_pair_disp.pfm motorcycle_pair_disp.png motorcycle_pair_disp_color.png motorcycle_pair_depthnorm.pfm; do
  [ -s "$tmp/out/$f" ] || fail "the moved dvanet_cl wrote no $f"
done
echo "check_install: PASS (prefix installed, moved to $P, consumer via find_package and pkg-config within the bars, dvanet_cl with the moved bundled model)"
