#!/usr/bin/env bash
# Runs a doctest binary (optionally under a tool such as oclgrind) and passes only when
#   * every process exits 0 (a sanitizer or oclgrind abort, before or after doctest's summary, fails),
#   * exactly NCASES test cases ran and passed, none failed or was skipped by a filter mismatch.
# Used by the CTest entries that run a filtered subset of a binary (tests/CMakeLists.txt), so that a
# renamed case cannot make a filter match nothing and a report after the summary cannot pass.
#
#   run_doctest.sh NCASES MODE BINARY [PREFIX ...] ::: [DOCTEST ARGS ...]
#     MODE  one:  one process, `PREFIX BINARY ARGS`
#           each: `BINARY --list-test-cases ARGS` names the cases; each runs in its own process
#                 (`PREFIX BINARY ARGS --test-case=NAME`), for tools that misbehave at the exit of a
#                 process that ran several cases (oclgrind 21.10's heap abort, see tests/CMakeLists.txt)
set -uo pipefail
[ $# -ge 4 ] || { echo "usage: $0 NCASES one|each BINARY [PREFIX ...] ::: [ARGS ...]" >&2; exit 2; }
ncases=$1 mode=$2 bin=$3
shift 3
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
case "$mode" in
  one)
    "${prefix[@]}" "$bin" "${args[@]}" 2>&1 | tee "$log"
    st=${PIPESTATUS[0]}
    [ "$st" -eq 0 ] || fail "exit status $st (${prefix[*]} $bin)"
    read -r n p f <<<"$(summary "$log")"
    [ -n "${n:-}" ] || fail "no doctest summary in the output"
    [ "$n" = "$ncases" ] && [ "$p" = "$ncases" ] && [ "$f" = 0 ] \
      || fail "expected $ncases cases run and passed, got $n run / $p passed / $f failed"
    ;;
  each)
    mapfile -t names < <("$bin" --list-test-cases --no-version "${args[@]}" 2>/dev/null \
      | sed -n '/^=*$/d; /^\[doctest\]/d; p')
    [ "${#names[@]}" = "$ncases" ] || fail "expected $ncases cases listed, got ${#names[@]}: ${names[*]}"
    for name in "${names[@]}"; do
      # doctest splits filters at commas; '?' matches any one character
      filt=${name//,/?}
      "${prefix[@]}" "$bin" "--test-case=$filt" 2>&1 | tee "$log"
      st=${PIPESTATUS[0]}
      [ "$st" -eq 0 ] || fail "exit status $st for case '$name'"
      read -r n p f <<<"$(summary "$log")"
      [ "${n:-}" = 1 ] && [ "${p:-}" = 1 ] && [ "${f:-}" = 0 ] \
        || fail "case '$name': expected 1 case run and passed, got ${n:-?} / ${p:-?} / ${f:-?}"
    done
    echo "run_doctest: $ncases cases, each in its own process, passed"
    ;;
  *) echo "$0: MODE must be one or each" >&2; exit 2 ;;
esac
