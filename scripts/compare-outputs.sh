#!/usr/bin/env bash
# Behaviour check for refactors: runs the same small study (16 replicas of the
# tests' tiny hopper: 4 openings x 2 wall frictions x 2 seeds, shared piles) with two
# kdem binaries and compares every output: run.h5 and settled.h5 of each replica
# and pile and study.h5 (h5diff), summary.json (all fields but timing and
# memory), exponents.csv and fits.md (bytes). Exit 0 when all are the same.
#   bash scripts/compare-outputs.sh OLD/kdem NEW/kdem
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 OLD_KDEM NEW_KDEM"; exit 2; }
old=$(realpath "$1"); new=$(realpath "$2")
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The tests' tiny hopper and tiny study (tests/tiny_hopper.hpp holds both as raw
# strings), run here with two seeds and a fourth opening (16 replicas).
raw_string() {
  /usr/bin/python3 -c 'import re, sys; print(re.search(sys.argv[2] + r" = R\"\((.*?)\)\";", open(sys.argv[1]).read(), re.S).group(1), end="")' \
    "$root/tests/tiny_hopper.hpp" "$1"
}
write_study() {
  mkdir -p "$1"
  raw_string kTinyHopperScene > "$1/base.toml"
  raw_string kTinyStudy > "$1/study.toml"
}
for side in old new; do
  write_study "$work/$side"
  bin=$old; [ $side = new ] && bin=$new
  (cd "$work/$side" && OMP_NUM_THREADS=${OMP_NUM_THREADS:-2} "$bin" study study.toml --set study.seeds=2 --set "sweep.hopper.opening=[4.0, 5.0, 6.0, 7.0]" > run.log 2>&1) ||
    { echo "compare-outputs: the $side binary failed:"; tail -5 "$work/$side/run.log"; exit 1; }
done
bad=0
cd "$work/old"
while IFS= read -r f; do
  h5diff "$work/old/$f" "$work/new/$f" > /dev/null 2>&1 || { echo "differs: $f"; bad=1; }
done < <(find S -name '*.h5' | sort)
while IFS= read -r f; do
  /usr/bin/python3 - "$work/old/$f" "$work/new/$f" <<'PY' || { echo "differs: $f"; bad=1; }
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
timing = ("wall_seconds", "particle_steps_per_second", "memory")
for j in (a, b):
    for k in [k for k in j if any(t in k for t in timing)]:
        j.pop(k)
sys.exit(0 if a == b else 1)
PY
done < <(find S -name summary.json | sort)
for f in S/exponents.csv S/fits.md; do cmp -s "$work/old/$f" "$work/new/$f" || { echo "differs: $f"; bad=1; }; done
n=$(find S -name run.h5 | wc -l)
[ $bad -eq 0 ] && echo "compare-outputs: the same outputs ($n replicas, their piles and the study's analysis)"
exit $bad
