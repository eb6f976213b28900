#!/usr/bin/env bash
# Quick start 2: set up, build, and run every test (GoogleTest through CTest).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/build.sh"
cd "${KDEM_BUILD_DIR:-$root/build}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
ctest --output-on-failure -j1 "$@"
