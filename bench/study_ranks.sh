#!/usr/bin/env bash
# The tiny study (tests/tiny_hopper.hpp: 6 replicas draining 2 piles) as one
# process on 2 threads, under `mpirun -np 1` and under `mpirun -np 2` (one
# thread per rank), interleaved over ROUNDS rounds so that the machine's drift
# hits every configuration alike. Prints each run's wall time, the per-round
# ratios, the medians, and the scheduling overhead: the seconds the ranks spent
# asking rank 0 for a unit, per unit dealt (execution.json). OMP_WAIT_POLICY is
# left as it is: the 2-thread process has the cores to itself, and passive
# waiting slows its many tiny kernels (130-sphere hoppers) several times over;
# the ranks run one thread each and never wait in OpenMP.
#
#   bash bench/study_ranks.sh [KDEM] [ROUNDS] [WORKDIR] [--set KEY=VALUE ...]
#   (defaults: build/kdem, 5, build-bench/study-ranks; the --set options go to
#   every `kdem study`, e.g. --set study.seeds=3 for 18 replicas)
# Needs an MPI build of kdem (`kdem version` says "mpi yes") and mpirun.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
kdem=$(realpath "${1:-$root/build/kdem}")
rounds=${2:-5}
work=${3:-$root/build-bench/study-ranks}
sets=("${@:4}")
"$kdem" version | grep -q '^mpi yes' || { echo "study_ranks: $kdem is built without MPI" >&2; exit 2; }
mpirun=(mpirun --oversubscribe)
[ "$(id -u)" -eq 0 ] && mpirun+=(--allow-run-as-root)
raw_string() {
  python3 -c 'import re, sys; print(re.search(sys.argv[2] + r" = R\"\((.*?)\)\";", open(sys.argv[1]).read(), re.S).group(1), end="")' \
    "$root/tests/tiny_hopper.hpp" "$1"
}
# run NAME COMMAND...: the study in a fresh folder; prints "seconds units waited
# run_seconds" (run_seconds: execution.json's, the replicas' part without the
# analysis and figures)
run() {
  local dir=$work/$1; shift
  rm -rf "$dir" && mkdir -p "$dir"
  raw_string kTinyHopperScene > "$dir/base.toml"
  raw_string kTinyStudy > "$dir/study.toml"
  local t0 t1
  t0=$(date +%s.%N)
  (cd "$dir" && "$@" study study.toml ${sets[@]+"${sets[@]}"} > study.log 2>&1) ||
    { echo "study_ranks: $* failed in $dir" >&2; tail -5 "$dir/study.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  python3 - "$dir/S/execution.json" "$t0" "$t1" <<'PY'
import json, sys
ex = json.load(open(sys.argv[1]))
units = len(ex["units"])
print(f"{float(sys.argv[3]) - float(sys.argv[2]):.3f} {units} {sum(ex['wait_seconds_per_rank']):.4f} "
      f"{ex['wall_seconds']:.3f}")
PY
}
declare -A wall
echo "round config wall_s units wait_s run_s"
for r in $(seq 1 "$rounds"); do
  for config in one2 np1 np2; do
    case $config in
      one2) out=$(run "$config" env OMP_NUM_THREADS=2 "$kdem") ;;
      np1) out=$(run "$config" "${mpirun[@]}" -x OMP_NUM_THREADS=1 -np 1 "$kdem") ;;
      np2) out=$(run "$config" "${mpirun[@]}" -x OMP_NUM_THREADS=1 -np 2 "$kdem") ;;
    esac
    echo "$r $config $out"
    wall[$r,$config]=$out
  done
done | tee "$work.txt"
python3 - "$work.txt" <<'PY'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1]) if l[0].isdigit()]
by = {}
for r, c, w, u, q, run in rows:
    by.setdefault(c, {})[r] = (float(w), int(u), float(q), float(run))
rounds = sorted(by["one2"], key=int)
def med(c, k): return statistics.median(by[c][r][k] for r in rounds)
for k, what in ((0, "command wall"), (3, "replica runs (execution.json wall_seconds)")):
    print(f"\nmedian {what}: " + ", ".join(f"{c} {med(c, k):.2f} s" for c in ("one2", "np1", "np2")))
    for a, b in (("one2", "np1"), ("one2", "np2"), ("np1", "np2")):
        ratios = [by[a][r][k] / by[b][r][k] for r in rounds]
        print(f"  {a} / {b}: per round " + " ".join(f"{x:.3f}" for x in ratios) +
              f"; median {statistics.median(ratios):.3f}")
for c in ("np1", "np2"):
    waits = [by[c][r][2] / by[c][r][1] for r in rounds if by[c][r][1]]
    print(f"{c}: scheduling overhead (rank waits for a unit) {1e3 * statistics.median(waits):.2f} ms per unit "
          f"({by[c][rounds[0]][1]} units)")
PY
