#!/bin/bash
# The short kill-and-resume soak for CI (issue 14; the long one's figures are in
# docs/reliability.md): the tiny hopper killed 20 times, the tiny batched study 10
# times, each resumed until it finishes and compared bit for bit with an
# uninterrupted run. About 1-2 minutes on one core.
#   bash tests/soak/ci.sh BUILD/kdem [WORK]     (exit 0: every output equal)
# Extra arguments for soak.py (e.g. --tolerate snapshot-order,dump-box) in SOAK_ARGS.
set -euo pipefail
KDEM=${1:-${KDEM:-build/kdem}}
WORK=${2:-${TMPDIR:-/tmp}/kdem-soak-ci.$$}
PY=${KDEM_SOAK_PYTHON:-/usr/bin/python3}
HERE=$(cd "$(dirname "$0")" && pwd)
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
if ! "$PY" -c 'import h5py, numpy' 2>/dev/null; then
  echo "soak: $PY has no h5py/numpy; skipped"
  exit 77  # CTest: SKIP_RETURN_CODE 77
fi
rc=0
"$PY" "$HERE/soak.py" hopper --kills 20 --seed 14 --kdem "$KDEM" --work "$WORK/hopper" --timeout 120 ${SOAK_ARGS:-} || rc=1
"$PY" "$HERE/soak.py" study --kills 10 --seed 14 --kdem "$KDEM" --work "$WORK/study" --timeout 180 ${SOAK_ARGS:-} || rc=1
if [ $rc -eq 0 ] && [ -z "${KEEP_SOAK:-}" ]; then rm -rf "$WORK"; else echo "soak: work left in $WORK"; fi
exit $rc
