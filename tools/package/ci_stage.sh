#!/usr/bin/env bash
# ci_stage.sh BUILD_DIR: the packaging stage of CI (issue 14), on the Release build folder of stage 1:
# the install tree (check_install.sh: install, move, consumer, tools) and the Debian package
# (check_deb.sh: cpack, Depends, apt-get install, run, dpkg -r). Installs the few Debian tools the
# checks need first (dpkg-dev for dpkg-shlibdeps, file for CPack, pkg-config), as .ci/run does for
# its packages. Prints each check's time; exit 0 = both passed.
set -euo pipefail
build=${1:?usage: ci_stage.sh BUILD_DIR}
here=$(cd "$(dirname "$0")" && pwd)
if command -v dpkg >/dev/null; then
  missing=""
  for p in dpkg-dev file pkg-config; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
  if [ -n "$missing" ]; then
    sudo=$(command -v sudo || true)
    $sudo apt-get update -qq
    $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing
  fi
fi
t0=$SECONDS
"$here/check_install.sh" "$build"
t1=$SECONDS
"$here/check_deb.sh" "$build"
echo "packaging stage: check_install $((t1 - t0)) s, check_deb $((SECONDS - t1)) s"
