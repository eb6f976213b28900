#!/usr/bin/env bash
# Quick start 1: set up, build, and run the default scene (the reduced hopper
# embedded in the binary, scenes/hopper-default.toml); extra arguments go to
# `kdem run` (for example --set output.dir=D). Builds the kdem target only (the
# tests are scripts/test.sh's); KDEM_BUILD_TARGETS names others.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
KDEM_BUILD_TARGETS="${KDEM_BUILD_TARGETS:-kdem}" bash "$root/scripts/build.sh"
cd "$root"
exec "${KDEM_BUILD_DIR:-$root/build}/kdem" run "$@"
