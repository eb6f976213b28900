#!/usr/bin/env bash
# CPU against GPU, to the bit: the same scenes run by two kdem builds, on the same
# or on different machines, compared file by file (scripts/compare_runs.py).
#   bash scripts/compare-backends.sh reference KDEM DIR      run the scenes with KDEM into DIR
#   bash scripts/compare-backends.sh check KDEM REF_DIR OUT  run them with KDEM into OUT, compare with REF_DIR
# The scenes (tests/tiny_hopper.hpp's tiny hopper and tiny study):
#   hopper/  the tiny hopper alone: fill, settle, drain (140,000 steps), a text dump
#            every 2000 steps and the stress every 1000;
#   batch/   the tiny study with study.share_settle=false: its 6 replicas in one engine;
#   study/   the tiny study as it is: 2 shared piles settled alone, 6 drains from them.
# Each runs in its own folder with relative paths, so the outputs of two machines
# compare as they are. KDEM_COMPARE_SCENES="hopper" runs a subset. Exit 0 when
# `check` finds everything the same.
set -euo pipefail
usage() { echo "usage: $0 reference KDEM DIR | check KDEM REF_DIR OUT_DIR" >&2; exit 2; }
[ $# -ge 3 ] || usage
mode=$1
kdem=$(realpath "$2")
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
case $mode in
  reference) [ $# -eq 3 ] || usage; out=$3 ;;
  check) [ $# -eq 4 ] || usage; ref=$(realpath "$3"); out=$4
    [ -f "$ref/kdem-version.log" ] || { echo "compare-backends: $ref holds no reference (run: $0 reference CPU_KDEM $3)" >&2; exit 2; } ;;
  *) usage ;;
esac
[ -x "$kdem" ] || { echo "compare-backends: no kdem binary at $2" >&2; exit 2; }
python=""
for p in "${KDEM_PYTHON:-}" /usr/bin/python3 python3; do
  [ -n "$p" ] && "$p" -c 'import h5py, numpy' 2>/dev/null && { python=$p; break; }
done
[ -n "$python" ] || { echo "compare-backends: no python3 with h5py and numpy (Debian: python3-h5py)" >&2; exit 2; }
run_in() {  # run_in FOLDER ARGS...: kdem ARGS in FOLDER (holding base.toml and study.toml)
  local dir=$1; shift
  bash "$root/scripts/tiny-scenes.sh" "$python" "$dir"
  local t0=$SECONDS
  (cd "$dir" && "$kdem" "$@" > kdem.log 2>&1) || { echo "compare-backends: kdem $* failed in $dir:"; tail -5 "$dir/kdem.log"; exit 1; }
  echo "compare-backends: $(basename "$dir"): kdem $1 in $((SECONDS - t0)) s"
}
rm -rf "$out"
mkdir -p "$out"
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
scenes=${KDEM_COMPARE_SCENES:-hopper batch study}  # a subset, for the tests
for s in $scenes; do
  case $s in
    hopper) run_in "$out/hopper" run base.toml --set output.dump=dump.txt --set output.dump_every=2000 --set hopper.stress_every=1000 ;;
    batch) run_in "$out/batch" study study.toml --set study.share_settle=false ;;
    study) run_in "$out/study" study study.toml ;;
    *) echo "compare-backends: unknown scene $s in KDEM_COMPARE_SCENES (hopper, batch, study)" >&2; exit 2 ;;
  esac
done
# The scene files are inputs, not results.
find "$out" -name '*.toml' -delete
"$kdem" version > "$out/kdem-version.log" 2>&1 || true  # logs are not compared
if [ "$mode" = check ]; then
  "$python" "$root/scripts/compare_runs.py" "$ref" "$out" --report "$out/compare.txt"
fi
