#!/usr/bin/env bash
# The Python tests of tools/, as CTest runs them (tests/CMakeLists.txt, label `python`):
#   synth       tools/synth/test_synth.py (numpy; OpenCV optional)
#   metrics     tools/eval/wrde_numpy.py --selftest (numpy)
#   cpu         tools/bench/cpu_kind.py --selftest (the CPU line of every benchmark figure)
#   reference   tools/reference/check_official.py (needs PyTorch and ../shared/official_fixture:
#               exit 77 = skipped, reported as such by CTest, when either is missing; CI installs no
#               PyTorch)
# Interpreter: $DVANET_PYTHON, else /usr/bin/python3 (Debian's, where python3-numpy lives).
set -u
here="$(cd "$(dirname "$0")" && pwd)"
py="${DVANET_PYTHON:-/usr/bin/python3}"
case "${1:-}" in
  synth) exec "$py" "$here/synth/test_synth.py" ;;
  metrics) exec "$py" "$here/eval/wrde_numpy.py" --selftest ;;
  cpu) exec "$py" "$here/bench/cpu_kind.py" --selftest ;;
  reference)
    if ! "$py" -c "import torch" 2>/dev/null; then
      echo "SKIPPED: $py has no PyTorch (check_official.py needs it; run it where torch is installed)"
      exit 77
    fi
    # The check reads every intermediate of the ORIGINAL code's fixture, which lives beside the
    # repository (../shared/official_fixture); the committed copy (tests/data/e2e/official) has only a
    # subset. A clone without that folder reports the test as skipped, naming the path.
    fix="$(cd "$here/.." && pwd)/../shared/official_fixture"
    if [ ! -f "$fix/weights.ckpt" ]; then
      echo "SKIPPED: $fix/weights.ckpt not found (check_official.py needs the full official fixture)"
      exit 77
    fi
    exec "$py" "$here/reference/check_official.py" "$fix" ;;
  *) echo "usage: $0 synth|metrics|cpu|reference" >&2; exit 2 ;;
esac
