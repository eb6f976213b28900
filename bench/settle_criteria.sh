#!/usr/bin/env bash
# Settle-criterion comparison at the seed's size (docs/hopper.md, "Settle criteria"):
# scenes/hopper-paper.toml at a = 14, mu_W = 0.3, seeds 1 and 2, three criteria
#   plateau10  no new kinetic-energy minimum for 10 tau (the presets' rule)
#   cap100     100 tau of settling (the longest affordable here; no plateau rule)
#   plateau3   no new minimum for 3 tau (the shortest)
# each drained until W is known to 3% (flow_rate_rel_err, >= 20 tau of steady window
# from N/N0 = 0.95, as in studies/seed-size.toml).
# Resumable: finished runs are kept, an interrupted one continues from its checkpoint.
#   KDEM=build/kdem OUT=crit THREADS=2 bash bench/settle_criteria.sh
#   python3 bench/settle_criteria_table.py crit     # the table of docs/hopper.md
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
K=${KDEM:-$root/build/kdem}
OUT=${OUT:-crit}
SCENE=${SCENE:-$root/scenes/hopper-paper.toml}
export OMP_NUM_THREADS=${THREADS:-2}
common=(--set hopper.opening=14 --set hopper.mu_wall=0.3 --set hopper.flow_rate_rel_err=0.03
        --set hopper.flow_rate_min_time=20 --set hopper.steady_from=0.95 --set hopper.settle_ke=1e-12
        --set output.checkpoint_every=200000 --set run.thermo_every=100000)
run() {  # name seed extra...
  local name=$1 seed=$2; shift 2
  local out=$OUT/$name-s$seed
  [ -f "$out/summary.json" ] && return 0
  mkdir -p "$OUT"
  if [ -f "$out/checkpoint.h5" ]; then "$K" run --resume "$out" > "$out.log" 2>&1
  else "$K" run "$SCENE" "${common[@]}" --set run.seed="$seed" --set output.dir="\"$out\"" "$@" > "$out.log" 2>&1; fi
}
for seed in 1 2; do run plateau10 "$seed" --set hopper.settle_window=10 --set hopper.settle_max_time=400; done
for seed in 1 2; do run plateau3 "$seed" --set hopper.settle_window=3 --set hopper.settle_max_time=400; done
for seed in 1 2; do run cap100 "$seed" --set hopper.settle_window=0 --set hopper.settle_max_time=100; done
