#!/usr/bin/env bash
# Tools.CompareBackendsSameOnOneAndTwoThreads: scripts/compare-backends.sh on its
# scenes, reference with 1 thread and check with 2, must find every output
# the same (the thread-count determinism of every file a run writes); then one
# position changed by 1e-12 in a copy of run.h5 and one digit in the dump must
# each be found (the comparison is not vacuous).
#   bash tests/compare_runs_check.sh KDEM SOURCE_DIR PYTHON
set -euo pipefail
kdem=$1 src=$2 python=$3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# Every scene of the GPU check: the hopper, the batched study and the study
# with shared piles (a study's plan carries this machine's calibration).
export KDEM_PYTHON=$python
OMP_NUM_THREADS=1 bash "$src/scripts/compare-backends.sh" reference "$kdem" "$work/ref"
OMP_NUM_THREADS=2 bash "$src/scripts/compare-backends.sh" check "$kdem" "$work/ref" "$work/two"
cp -r "$work/two" "$work/bad"
"$python" - "$work/bad/hopper/out/run.h5" <<'PY'
import sys, h5py
with h5py.File(sys.argv[1], "r+") as f:
    d = f["final_state/x"]
    a = d[()]
    a[-1, 1] += 1e-12
    d[...] = a
PY
if "$python" "$src/scripts/compare_runs.py" "$work/ref" "$work/bad" > "$work/bad.txt"; then
  echo "compare_runs missed a changed position"; exit 1
fi
grep -q "final_state/x differs" "$work/bad.txt" || { cat "$work/bad.txt"; exit 1; }
cp "$work/two/hopper/out/run.h5" "$work/bad/hopper/out/run.h5"
"$python" - "$work/bad/hopper/out/dump.txt" <<'PY'
import re, sys
text = open(sys.argv[1]).read().rstrip("\n")
m = list(re.finditer(r"[0-9]", text))[-1]  # the last digit of the last row, one up
text = text[: m.start()] + str((int(m.group()) + 1) % 10) + text[m.end():]
open(sys.argv[1], "w").write(text + "\n")
PY
if "$python" "$src/scripts/compare_runs.py" "$work/ref" "$work/bad" > "$work/bad.txt"; then
  echo "compare_runs missed a changed dump"; exit 1
fi
grep -q "dump.txt: bytes differ" "$work/bad.txt" || { cat "$work/bad.txt"; exit 1; }
echo "compare-backends: same on 1 and 2 threads; a changed position and a changed dump digit found"
