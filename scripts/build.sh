#!/usr/bin/env bash
# Sets up dependencies (scripts/setup.sh) and builds kdem into build/.
# Extra arguments are passed to CMake (e.g. -DKokkos_ROOT=/opt/kokkos-cuda).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/setup.sh"
build="${KDEM_BUILD_DIR:-$root/build}"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE="${KDEM_BUILD_TYPE:-Release}" "$@" >/dev/null
cmake --build "$build" -j "$(nproc)"
