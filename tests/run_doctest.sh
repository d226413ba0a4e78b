#!/usr/bin/env bash
# Runs a doctest binary (optionally under a tool such as oclgrind) and passes only when
#   * every process exits 0 (a sanitizer or oclgrind abort, before or after doctest's summary, fails),
#   * exactly NCASES test cases ran and passed, none failed or was skipped by a filter mismatch.
# Used by the CTest entries that run a filtered subset of a binary (tests/CMakeLists.txt), so that a
# renamed case cannot make a filter match nothing and a report after the summary cannot pass.
#
#   run_doctest.sh NCASES BINARY [PREFIX ...] ::: [DOCTEST ARGS ...]    runs `PREFIX BINARY ARGS`
set -uo pipefail
[ $# -ge 3 ] || { echo "usage: $0 NCASES BINARY [PREFIX ...] ::: [ARGS ...]" >&2; exit 2; }
ncases=$1 bin=$2
shift 2
prefix=()
while [ $# -gt 0 ] && [ "$1" != ":::" ]; do prefix+=("$1"); shift; done
[ "${1:-}" = ":::" ] || { echo "$0: missing ':::' before the doctest arguments" >&2; exit 2; }
shift
args=("$@")
fail() { echo "run_doctest: $*" >&2; exit 1; }

# "[doctest] test cases: 3 | 3 passed | 0 failed | 12 skipped" -> "3 3 0"
summary() { sed -n 's/^\[doctest\] test cases: *\([0-9]*\) | *\([0-9]*\) passed | *\([0-9]*\) failed.*/\1 \2 \3/p' "$1" | tail -1; }

log=$(mktemp)
trap 'rm -f "$log"' EXIT
"${prefix[@]}" "$bin" "${args[@]}" 2>&1 | tee "$log"
st=${PIPESTATUS[0]}
[ "$st" -eq 0 ] || fail "exit status $st (${prefix[*]} $bin)"
read -r n p f <<<"$(summary "$log")"
[ -n "${n:-}" ] || fail "no doctest summary in the output"
[ "$n" = "$ncases" ] && [ "$p" = "$ncases" ] && [ "$f" = 0 ] \
  || fail "expected $ncases cases run and passed, got $n run / $p passed / $f failed"
