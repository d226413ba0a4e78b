#!/usr/bin/env bash
# Builds the GPU check bundle (bench/make_device_bundle.sh) and runs a reduced check with it on PoCL,
# in a clean environment, as the NVIDIA machine will run the full one:
#
#   tools/package/check_device_bundle.sh [BUILD_DIR] [--chroot] [--seed-cache DIR]
#
# - `env -i`: the archive is unpacked into a fresh folder and device_check.sh runs with an empty
#   environment but PATH=/usr/bin:/bin (PoCL itself executes the system linker `ld`), with
#   --icd libpocl.so.2 instead of the NVIDIA search, at 64x128 / maxdisp 64, one run per path.
# - `--chroot` (root only): the same inside an empty chroot holding only the unpacked bundle, PoCL
#   with its own libraries, data files and `ld`, and no glibc but the bundle's (the chroot's
#   /lib64/ld-linux-x86-64.so.2 and libc.so.6 are links into the bundle's lib/), with fresh /proc
#   and /sys mounts (PoCL's hwloc needs them; unmounted before the folder is removed). It reuses the
#   env -i run's caches (ours and PoCL's kernel cache): PoCL cannot link a kernel inside the chroot,
#   which holds `ld` but no libc or libgcc to link against ("Final linking of kernel ... failed").
# - `--seed-cache DIR`: the program binaries (*.bin) of DIR, e.g. the test suite's program cache,
#   are copied into the cache first, so the env -i run skips the OpenCL C front end for the programs
#   the suite built (PoCL still generates and links their work-group functions). CI passes stage 1's.
# Then the JSON is checked: complete, every step exit code 0, every parity and self-test passed,
# every benchmark with a median time and a peak device memory. Exit code 0 when all holds.
# The compiled programs are kept in BUILD_DIR/device-check-cache between runs (cold: about 4 min
# on 2 cores; warm: about 1 min).
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD=build CHROOT=0 SEED=
while [ $# -gt 0 ]; do
  case "$1" in
    --chroot) CHROOT=1 ;;
    --seed-cache) [ $# -ge 2 ] || { echo "check_device_bundle.sh: --seed-cache needs a folder" >&2; exit 2; }; SEED=$2; shift ;;
    -*) echo "check_device_bundle.sh: unknown option $1" >&2; exit 2 ;;
    *) BUILD=$1 ;;
  esac
  shift
done
[ -z "$SEED" ] || [ -d "$SEED" ] || { echo "check_device_bundle.sh: --seed-cache $SEED is not a folder" >&2; exit 2; }
POCL=$(readlink -f /usr/lib/x86_64-linux-gnu/libpocl.so.2)
[ -f "$POCL" ] || { echo "check_device_bundle.sh: PoCL (libpocl.so.2) is not installed" >&2; exit 2; }
WORK=$(mktemp -d "${TMPDIR:-/tmp}/dvanet-bundle-check.XXXXXX")
MOUNTS=()
cleanup() {  # the chroot's kernel file systems are unmounted before anything is removed
  local m
  for m in "${MOUNTS[@]}"; do umount "$m" 2>/dev/null || umount -l "$m" 2>/dev/null || true; done
  rm -rf --one-file-system "$WORK"
}
trap cleanup EXIT
bench/make_device_bundle.sh "$WORK/made" "$BUILD"
CACHE=$(mkdir -p "$BUILD/device-check-cache" && cd "$BUILD/device-check-cache" && pwd)
if [ -n "$SEED" ]; then
  find "$SEED" -maxdepth 1 -name '*.bin' -type f -exec cp -n {} "$CACHE/" \;
  echo "seeded the program cache with the $(find "$SEED" -maxdepth 1 -name '*.bin' -type f | wc -l) binaries of $SEED"
fi

check_json() {  # check_json FILE: the JSON is complete and every step passed
  /usr/bin/python3 - "$1" <<'EOF'
import json, sys
j = json.load(open(sys.argv[1]))
bad = []
s = j["summary"]
if not s["complete"]: bad.append("summary.complete is false")
names = [t["name"] for t in j["steps"]]
want = ["list"] + ["parity-" + p for p in ("auto", "direct-rows", "direct-linear", "winograd2", "winograd4", "clblast3d", "clblast2d", "fp16")] \
     + ["self-test-linear", "self-test-rows"]
for n in want:
    if n not in names: bad.append("step %s missing" % n)
benches = [t for t in j["steps"] if t["name"].startswith("bench-")]
if len(benches) != 8: bad.append("%d benchmark steps, expected 8" % len(benches))
for t in j["steps"]:
    r = t.get("result")
    if t.get("rc") != 0 or r is None: bad.append("%s: rc %s, result %s" % (t["name"], t.get("rc"), "present" if r else "none")); continue
    if t["name"].startswith("parity-") and not r["pass"]: bad.append("%s: mean %g max %g" % (t["name"], r["mean_abs"], r["max_abs"]))
    if t["name"].startswith("self-test") and not (r["default_pass"] and r["all_ran_pass"]): bad.append(t["name"] + ": a path failed")
    if t["name"].startswith(("bench-", "profile-")) and not (r["median_ms"] > 0 and r["peak_device_bytes"] > 0): bad.append(t["name"] + ": no time or memory")
    if t["name"].startswith("profile-") and len(r.get("layer_ms", {})) < 50: bad.append(t["name"] + ": no per-layer times")
    if t["name"] == "list" and not r["devices"]: bad.append("list: no device")
print("%s: %d steps, %d passed, %s s, driver %s" % (sys.argv[1], s["steps"], s["passed"], s["elapsed_s"], j["driver"]["icd"]))
for t in j["steps"]:
    r = t["result"] or {}
    if "mean_abs" in r: print("  %-22s mean %.3g max %.3g px" % (t["name"], r["mean_abs"], r["max_abs"]))
    elif "median_ms" in r: print("  %-22s median %.1f ms, peak %.1f MiB" % (t["name"], r["median_ms"], r["peak_device_bytes"] / 2**20))
if bad:
    print("FAILED:\n  " + "\n  ".join(bad)); sys.exit(1)
EOF
}

# ---- env -i
mkdir -p "$WORK/envi"
tar -C "$WORK/envi" -xzf "$WORK/made/dvanet-device-check.tar.gz"
t0=$(date +%s)
env -i PATH=/usr/bin:/bin "$WORK/envi/dvanet-device-check/device_check.sh" --icd "$POCL" --quick \
  --cache "$CACHE" --out "$WORK/envi/out" > "$WORK/envi.log" 2>&1 || true
echo "env -i run: $(( $(date +%s) - t0 )) s"
check_json "$WORK/envi/out/device_check.json" || { tail -30 "$WORK/envi.log"; exit 1; }

[ $CHROOT = 1 ] || exit 0
# ---- empty chroot: the bundle, PoCL (+ its libraries, data files and ld), nothing else
[ "$(id -u)" = 0 ] || { echo "check_device_bundle.sh: --chroot needs root" >&2; exit 2; }
R="$WORK/root" L=usr/lib/x86_64-linux-gnu
mkdir -p "$R/$L" "$R/usr/bin" "$R/usr/share" "$R/lib64" "$R/usr/lib/llvm-15/lib" "$R/tmp" "$R/out"
ln -s usr/lib "$R/lib"
tar -C "$R" -xzf "$WORK/made/dvanet-device-check.tar.gz"
glibc_part() { case "$1" in libc.so.6|libm.so.6|libdl.so.2|libpthread.so.0|librt.so.1|ld-linux-x86-64.so.2) return 0 ;; esac; return 1; }
ld_bin=$(readlink -f /usr/bin/ld)
for f in "$POCL" /$L/pocl/*.so "$ld_bin"; do
  ldd "$f" | while read -r a b c _; do
    # ("not found": libpocl-devices-basic.so, which sits beside the pthread device in pocl/, copied below)
    [ "$b" = "=>" ] && [ "$c" != not ] && ! glibc_part "$a" && [ ! -e "$R/$L/$a" ] && cp -L "$c" "$R/$L/$a"
    true
  done
done
cp -L "$POCL" "$R/$L/libpocl.so.2"
cp -r /$L/pocl "$R/$L/"
cp -r /usr/share/pocl "$R/usr/share/"
cp -r /usr/lib/llvm-15/lib/clang "$R/usr/lib/llvm-15/lib/"
cp -L "$ld_bin" "$R/usr/bin/ld"
# the only glibc in the chroot is the bundle's
ln -s /dvanet-device-check/lib/ld-linux-x86-64.so.2 "$R/lib64/ld-linux-x86-64.so.2"
for g in libc.so.6 libm.so.6 libdl.so.2 libpthread.so.0 librt.so.1; do ln -s "/dvanet-device-check/lib/$g" "$R/$L/$g"; done
mkdir -p "$R/cache" && cp -a "$CACHE/." "$R/cache/"
# /proc and /sys: the kernel's interfaces, which any machine has (PoCL's hwloc reads the CPU
# topology there; NVIDIA's driver reads them too), fresh mounts, not the host's files.
mkdir -p "$R/proc" "$R/sys"
mount -t proc proc "$R/proc" && MOUNTS+=("$R/proc")
mount -t sysfs -o ro sysfs "$R/sys" && MOUNTS+=("$R/sys")
echo "chroot: $(du -smx "$R" | cut -f1) MiB ($(ls "$R/$L" | wc -l) entries in /$L)"
t0=$(date +%s)
env -i PATH=/usr/bin "$(command -v chroot)" "$R" /dvanet-device-check/lib/ld-linux-x86-64.so.2 --library-path /dvanet-device-check/lib \
  /dvanet-device-check/bin/bash /dvanet-device-check/device_check.sh --icd /$L/libpocl.so.2 --quick --cache /cache \
  --out /out > "$WORK/chroot.log" 2>&1 || true
echo "chroot run: $(( $(date +%s) - t0 )) s"
check_json "$R/out/device_check.json" || { tail -30 "$WORK/chroot.log"; exit 1; }
