#!/usr/bin/env bash
# Sets up dependencies (scripts/setup.sh) and builds kdem.
#   bash scripts/build.sh [CMAKE_ARGS...]          OpenMP build in build/
#   bash scripts/build.sh --cuda [CMAKE_ARGS...]   CUDA build in build-cuda/ (docs/gpu.md)
# Extra arguments are passed to CMake (e.g. -DKokkos_ROOT=/opt/kokkos-cuda).
# KDEM_BUILD_DIR overrides the build folder, KDEM_BUILD_TARGETS the targets (default all).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cuda=0
args=()
for a in "$@"; do
  if [ "$a" = --cuda ]; then cuda=1; else args+=("$a"); fi
done
targets=()
for t in ${KDEM_BUILD_TARGETS:-}; do targets+=(--target "$t"); done
if [ $cuda = 1 ]; then
  bash "$root/scripts/setup.sh" --cuda
  build="${KDEM_BUILD_DIR:-$root/build-cuda}"
  # The host compiler is nvcc's (g++-11); the CUDA Kokkos and its kdem-nvcc come
  # from setup.sh; the binary is portable across CPUs (no -march=native).
  cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE="${KDEM_BUILD_TYPE:-Release}" \
    -DKokkos_ROOT="$root/.deps/kokkos-cuda" -DCMAKE_CXX_COMPILER=g++-11 -DCMAKE_C_COMPILER=gcc-11 \
    -DKDEM_NATIVE=OFF ${args[@]+"${args[@]}"} >/dev/null
else
  bash "$root/scripts/setup.sh"
  build="${KDEM_BUILD_DIR:-$root/build}"
  cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE="${KDEM_BUILD_TYPE:-Release}" ${args[@]+"${args[@]}"} >/dev/null
fi
cmake --build "$build" -j "$(nproc)" ${targets[@]+"${targets[@]}"}
