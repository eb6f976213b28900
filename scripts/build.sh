#!/usr/bin/env bash
# Sets up dependencies (scripts/setup.sh) and builds kdem.
#   bash scripts/build.sh [CMAKE_ARGS...]          OpenMP build in build/
#   bash scripts/build.sh --cuda [CMAKE_ARGS...]   CUDA build in build-cuda/ (docs/gpu.md)
#   bash scripts/build.sh --hip [CMAKE_ARGS...]    HIP build in build-hip/ (docs/gpu.md)
# Extra arguments are passed to CMake (e.g. -DKokkos_ROOT=/opt/kokkos-cuda).
# KDEM_BUILD_DIR overrides the build folder, KDEM_BUILD_TARGETS the targets (default all).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cuda=0 hip=0
args=()
for a in "$@"; do
  case "$a" in
    --cuda) cuda=1 ;;
    --hip) hip=1 ;;
    *) args+=("$a") ;;
  esac
done
[ $((cuda + hip)) -le 1 ] || { echo "scripts/build.sh: give --cuda or --hip, not both" >&2; exit 2; }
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
elif [ $hip = 1 ]; then
  bash "$root/scripts/setup.sh" --hip
  build="${KDEM_BUILD_DIR:-$root/build-hip}"
  # The host compiler is the system g++; Kokkos' compile launcher sends the Kokkos
  # sources to the HIP Kokkos' hipcc (ROCm 5.2.3, clang-15). Portable host code.
  cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE="${KDEM_BUILD_TYPE:-Release}" \
    -DKokkos_ROOT="$root/.deps/kokkos-hip" -DCMAKE_CXX_COMPILER=g++ -DCMAKE_C_COMPILER=gcc \
    -DKDEM_HIP_ARCH="$(cat "$root/.deps/kokkos-hip/.kdem-hip-arch")" -DKDEM_NATIVE=OFF ${args[@]+"${args[@]}"} >/dev/null
else
  bash "$root/scripts/setup.sh"
  build="${KDEM_BUILD_DIR:-$root/build}"
  cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE="${KDEM_BUILD_TYPE:-Release}" ${args[@]+"${args[@]}"} >/dev/null
fi
cmake --build "$build" -j "$(nproc)" ${targets[@]+"${targets[@]}"}
