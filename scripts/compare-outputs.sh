#!/usr/bin/env bash
# Behaviour check for refactors: the scenes of scripts/compare-backends.sh (the
# tests' tiny hopper alone, the tiny study as one filling batch, the tiny study
# with shared piles and its drains in one batch) run by two kdem binaries on this
# machine, and every output compared to the bit by scripts/compare_runs.py (all
# of run.h5, settled.h5, study.h5, summary.json and study.json but the timing and
# machine fields; the dump, exponents.csv and fits.md byte for byte).
# Exit 0 when all are the same.
#   bash scripts/compare-outputs.sh OLD/kdem NEW/kdem
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 OLD_KDEM NEW_KDEM"; exit 2; }
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
bash "$root/scripts/compare-backends.sh" reference "$1" "$work/old"
bash "$root/scripts/compare-backends.sh" check "$2" "$work/old" "$work/new"
