#!/usr/bin/env bash
# The Python tests of tools/, as CTest runs them (tests/CMakeLists.txt, label `python`):
#   synth       tools/synth/test_synth.py (numpy; OpenCV optional)
#   metrics     tools/eval/wrde_numpy.py --selftest (numpy)
#   reference   tools/reference/check_official.py (needs PyTorch: exit 77 = skipped, reported as
#               such by CTest, when /usr/bin/python3 has no torch; CI installs no PyTorch)
# Interpreter: $DVANET_PYTHON, else /usr/bin/python3 (Debian's, where python3-numpy lives).
set -u
here="$(cd "$(dirname "$0")" && pwd)"
py="${DVANET_PYTHON:-/usr/bin/python3}"
case "${1:-}" in
  synth) exec "$py" "$here/synth/test_synth.py" ;;
  metrics) exec "$py" "$here/eval/wrde_numpy.py" --selftest ;;
  reference)
    if ! "$py" -c "import torch" 2>/dev/null; then
      echo "SKIPPED: $py has no PyTorch (check_official.py needs it; run it where torch is installed)"
      exit 77
    fi
    exec "$py" "$here/reference/check_official.py" ;;
  *) echo "usage: $0 synth|metrics|reference" >&2; exit 2 ;;
esac
