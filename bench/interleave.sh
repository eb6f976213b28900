#!/usr/bin/env bash
# Interleaved A/B runs of kdem binaries on one scene (docs/performance.md): on a
# machine whose speed drifts, only runs taken in turns compare. Prints one line
# per run (name, particle-steps/s, wall seconds, precision) and, at the end, each
# binary's median ratio to the first over the rounds. Each run writes
# WORK/out-NAME/final.data, so outputs can be compared byte for byte (cmp).
#   bench/interleave.sh SCENE.toml STEPS ROUNDS NAME=BINARY[:EXTRA ARGS] ...
#   OMP_NUM_THREADS sets the threads (default 2); WORK the run folder (default .).
set -euo pipefail
[ $# -ge 4 ] || { sed -n 2,8p "$0"; exit 2; }
scene=$(realpath "$1"); steps=$2; rounds=$3; shift 3
work=${WORK:-.}
mkdir -p "$work"
results=$(mktemp)
trap 'rm -f "$results"' EXIT
for r in $(seq "$rounds"); do
  for spec in "$@"; do
    name=${spec%%=*}; rest=${spec#*=}; bin=${rest%%:*}; extra=""
    [[ "$rest" == *:* ]] && extra=${rest#*:}
    out="$work/out-$name"
    # shellcheck disable=SC2086  # extra holds several --set arguments
    OMP_NUM_THREADS=${OMP_NUM_THREADS:-2} "$bin" run "$scene" --set run.steps="$steps" \
      --set output.dir="\"$out\"" --set output.final_data='"final.data"' $extra >"$work/log-$name.txt" 2>&1 ||
      { echo "$name failed: $work/log-$name.txt" >&2; exit 1; }
    line=$(/usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print('%s %.4g %.3f %s' % (sys.argv[2], d['particle_steps_per_second'], d['wall_seconds'], d['features'].get('precision', 'double')))" "$out/summary.json" "$name")
    echo "$line" | tee -a "$results"
  done
done
/usr/bin/python3 - "$results" <<'PY'
import collections, statistics, sys
runs = collections.defaultdict(list)
order = []
for line in open(sys.argv[1]):
    name, rate = line.split()[:2]
    if name not in runs:
        order.append(name)
    runs[name].append(float(rate))
first = runs[order[0]]
for name in order[1:]:
    ratios = [a / b for a, b in zip(runs[name], first)]
    print("%s / %s: median %.3f (rounds %s)" % (name, order[0], statistics.median(ratios),
                                                 " ".join("%.3f" % x for x in ratios)))
PY
