#!/usr/bin/env bash
# check_deb.sh BUILD_DIR: the Debian package of a configured and built BUILD_DIR (issue 14):
#   1. `cpack -G DEB` in BUILD_DIR makes dvanet-cl_<version>_<arch>.deb;
#   2. its Depends (dpkg-shlibdeps) names the runtime libraries of CLBlast, OpenCV and the OpenCL ICD
#      loader, Recommends is "pocl-opencl-icd | opencl-icd", and its only control files are control,
#      md5sums, shlibs, and the postinst / postrm that CPack writes for a library in /usr/lib, which
#      run ldconfig and nothing else;
#   3. apt-get installs it (as root, or through sudo); /usr/bin/dvanet_cl loads /usr/lib's
#      libdvanet.so, takes /usr/share/dvanet-cl/models' bundled model and runs the bundled example
#      (--device 0 --maxdisp 64); examples/consumer builds against /usr with find_package alone;
#   4. dpkg -r removes it and none of its files, nor its folders, nor the ldconfig entry, is left
#      (dpkg then knows it as "config-files" because it has a postrm; --purge forgets it).
# Where dpkg is absent it prints "SKIP: ..." and exits 0 (a non-Debian machine); where the package
# is already installed it refuses (exit 1) rather than remove someone's installation.
# DVANET_PKG_DEVICE: OpenCL device index (default 0). Exit 0 = pass; any failure exits 1.
set -euo pipefail
build=$(cd "${1:?usage: check_deb.sh BUILD_DIR}" && pwd)
src=$(cd "$(dirname "$0")/../.." && pwd)
dev=${DVANET_PKG_DEVICE:-0}
fail() { echo "check_deb: $*" >&2; exit 1; }
# loads EXE LIB: EXE's dynamic loader resolves LIB's SONAME to the file LIB (symlinks resolved).
loads() { [ "$(readlink -f "$(ldd "$1" | awk -v n="$(basename "$2")" '$1 == n {print $3}')")" = "$(readlink -f "$2")" ]; }
if ! command -v dpkg >/dev/null || ! command -v dpkg-shlibdeps >/dev/null; then
  echo "check_deb: SKIP: dpkg / dpkg-shlibdeps absent (not a Debian system; install dpkg-dev): the .deb was not checked"
  exit 0
fi
as_root=""
[ "$(id -u)" = 0 ] || as_root=$(command -v sudo) || fail "needs root or sudo to install the package"
if dpkg -s dvanet-cl >/dev/null 2>&1 && dpkg -s dvanet-cl | grep -q '^Status: install ok installed'; then
  fail "dvanet-cl is already installed here; remove it first (dpkg -r dvanet-cl)"
fi
tmp=$(mktemp -d /tmp/dvanet-deb.XXXXXX)
cleanup() {
  # Never leave the package installed, whatever failed.
  if dpkg -s dvanet-cl >/dev/null 2>&1; then $as_root dpkg --purge dvanet-cl >/dev/null 2>&1 || true; fi
  rm -rf "$tmp"
}
trap cleanup EXIT

# 1. Build the package.
version=$(sed -n 's/^CMAKE_PROJECT_VERSION:STATIC=//p' "$build/CMakeCache.txt")
arch=$(dpkg --print-architecture)
deb="$build/dvanet-cl_${version}_${arch}.deb"
rm -f "$deb"
(cd "$build" && cpack -G DEB) >"$tmp/cpack.log" 2>&1 || { cat "$tmp/cpack.log" >&2; fail "cpack -G DEB failed"; }
[ -f "$deb" ] || fail "cpack made no $(basename "$deb") ($(ls "$build"/*.deb 2>/dev/null | tr '\n' ' '))"

# 2. Its control data.
dpkg-deb -f "$deb" Package Version Architecture Depends Recommends | sed 's/^/  /'
[ "$(dpkg-deb -f "$deb" Version)" = "$version" ] || fail "Version is not $version"
depends=$(dpkg-deb -f "$deb" Depends)
for want in libclblast libopencv-core libopencv-imgcodecs 'ocl-icd-libopencl1' libstdc++6 libc6; do
  grep -q -- "$want" <<<"$depends" || fail "Depends has no $want: $depends"
done
[ "$(dpkg-deb -f "$deb" Recommends)" = "pocl-opencl-icd | opencl-icd" ] || fail "Recommends is '$(dpkg-deb -f "$deb" Recommends)'"
dpkg-deb -e "$deb" "$tmp/control"
extra=$(ls "$tmp/control" | grep -Evx 'control|md5sums|shlibs|postinst|postrm' || true)
[ -z "$extra" ] || fail "unexpected control files (maintainer scripts?): $extra"
for script in postinst postrm; do  # CPack's ldconfig calls for a library in /usr/lib, and nothing else
  [ -f "$tmp/control/$script" ] || continue
  other=$(grep -Evx '#!/bin/sh|set -e|if \[ "\$1" = "(configure|remove)" \]; then|[[:space:]]*ldconfig|fi|' "$tmp/control/$script" || true)
  [ -z "$other" ] || fail "$script does more than run ldconfig: $other"
done
grep -qx "libdvanet ${version%%.*} dvanet-cl (= $version)" "$tmp/control/shlibs" || fail "shlibs: $(cat "$tmp/control/shlibs")"
dpkg-deb -c "$deb" | awk '{print $6}' | sed 's|^\./|/|; s|/$||' | grep -v '^$' >"$tmp/contents"
grep -qx /usr/bin/dvanet_cl "$tmp/contents" && grep -qx "/usr/lib/libdvanet.so.${version%%.*}" "$tmp/contents" \
  && grep -qx /usr/share/dvanet-cl/examples/motorcycle_pair.png "$tmp/contents" || fail "the package lacks the tools, the library or the example"
while read -r f; do  # the package's own files must not be there before (else "nothing left" proves nothing)
  case "$f" in /usr|/usr/bin|/usr/lib|/usr/include|/usr/share|/usr/lib/cmake|/usr/lib/pkgconfig|/usr/share/doc) continue ;; esac
  [ ! -e "$f" ] || fail "$f exists before the package is installed"
done <"$tmp/contents"

# 3. Install with apt-get, run from /usr/bin.
$as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$deb" >"$tmp/apt.log" 2>&1 \
  || { cat "$tmp/apt.log" >&2; fail "apt-get install failed"; }
dpkg -s dvanet-cl | grep -q '^Status: install ok installed' || fail "dvanet-cl is not installed after apt-get"
command -v dvanet_cl | grep -qx /usr/bin/dvanet_cl || fail "dvanet_cl is not /usr/bin/dvanet_cl on PATH"
loads /usr/bin/dvanet_cl "/usr/lib/libdvanet.so.${version%%.*}" || fail "/usr/bin/dvanet_cl does not load /usr/lib/libdvanet.so"
/usr/bin/dvanet_cl --version | grep -q "library $version" || fail "dvanet_cl --version does not say library $version"
/usr/bin/dvanet_cl --info | grep -qE '^weights +/usr/share/dvanet-cl/models/dvanet_synth.safetensors$' || fail "dvanet_cl does not take /usr/share/dvanet-cl/models' model"
(cd "$tmp" && /usr/bin/dvanet_cl --device "$dev" --maxdisp 64 -q -o "$tmp/out" /usr/share/dvanet-cl/examples/motorcycle_pair.png) \
  || fail "/usr/bin/dvanet_cl failed on the bundled example"
[ -s "$tmp/out/motorcycle_pair_disp.pfm" ] || fail "/usr/bin/dvanet_cl wrote no disparity"
cmake -S /usr/share/dvanet-cl/examples/consumer -B "$tmp/consumer" >"$tmp/c.log" 2>&1 && cmake --build "$tmp/consumer" >>"$tmp/c.log" 2>&1 \
  || { cat "$tmp/c.log" >&2; fail "the installed examples/consumer does not build against /usr"; }
loads "$tmp/consumer/dvanet_consumer" "/usr/lib/libdvanet.so.${version%%.*}" || fail "the consumer does not load /usr/lib/libdvanet.so"

# 4. Remove; nothing left.
dpkg -L dvanet-cl >"$tmp/installed"
$as_root dpkg -r dvanet-cl >"$tmp/remove.log" 2>&1 || { cat "$tmp/remove.log" >&2; fail "dpkg -r dvanet-cl failed"; }
# A package with a postrm stays known to dpkg as "config-files" after -r (it has no conffile, so
# nothing is kept on disk); anything else than that or "not installed" is a failure.
status=$(dpkg-query -W -f='${Status}' dvanet-cl 2>/dev/null || true)
case "$status" in ""|"deinstall ok config-files"|"unknown ok not-installed") ;; *) fail "dvanet-cl is '$status' after dpkg -r" ;; esac
[ -z "$(dpkg-query -W -f='${Conffiles}' dvanet-cl 2>/dev/null || true)" ] || fail "dvanet-cl keeps conffiles after dpkg -r"
left=""
while read -r f; do
  case "$f" in /.|/usr|/usr/bin|/usr/lib|/usr/include|/usr/share|/usr/lib/cmake|/usr/lib/pkgconfig|/usr/share/doc) continue ;; esac
  [ ! -e "$f" ] || left="$left $f"
done <"$tmp/installed"
[ -z "$left" ] || fail "left after dpkg -r:$left"
if grep -q libdvanet <<<"$(ldconfig -p)"; then fail "ldconfig still lists libdvanet after dpkg -r"; fi
$as_root dpkg --purge dvanet-cl >/dev/null 2>&1 || fail "dpkg --purge dvanet-cl failed"
if dpkg -s dvanet-cl >/dev/null 2>&1; then fail "dpkg still knows dvanet-cl after --purge"; fi
echo "check_deb: PASS ($(basename "$deb"): Depends from dpkg-shlibdeps, installed with apt-get, ran from /usr/bin, removed with nothing left)"
