#!/usr/bin/env bash
# Rehearse a new machine: clone this repository's committed HEAD into a temporary folder, set up a
# new virtual environment there from requirements.lock, and run `make test` in it.
#
#   scripts/fresh-clone-test.sh              as this machine is
#   scripts/fresh-clone-test.sh --simd-off   with NumPy's widest SIMD level switched off
#                                            (NPY_DISABLE_CPU_FEATURES: x86-64-v4 where the CPU has
#                                            AVX-512, else x86-64-v3), the stand-in for another CPU
#
# Only committed work is tested (uncommitted changes stay behind). The clone is removed at the
# end unless KEEP=1. Exit code: make test's.
set -euo pipefail
top=$(git -C "$(dirname "$0")/.." rev-parse --show-toplevel)
simd_off=0
[ "${1:-}" = "--simd-off" ] && simd_off=1

tmp=$(mktemp -d)
trap '[ "${KEEP:-0}" = 1 ] || rm -rf "$tmp"' EXIT
git clone -q "$top" "$tmp/demval"
cd "$tmp/demval"
echo "fresh-clone-test: $(git log -1 --format='%h %s') in $tmp/demval" >&2
make setup
if [ "$simd_off" = 1 ]; then
  off=$(.venv/bin/python -c "from validation.environment import widest_simd_off; print(widest_simd_off())")
  [ -n "$off" ] || { echo "fresh-clone-test: NumPy runs no x86-64-v3/v4 SIMD level here; nothing to switch off" >&2; exit 2; }
  export NPY_DISABLE_CPU_FEATURES="$off"
  echo "fresh-clone-test: NPY_DISABLE_CPU_FEATURES='$off' (NumPy now runs: $(.venv/bin/python -c \
    'from validation.environment import numpy_simd; print(" ".join(numpy_simd()) or "baseline only")'))" >&2
fi
start=$(date +%s)
make test
echo "fresh-clone-test: make test passed in $(( $(date +%s) - start )) s" >&2
