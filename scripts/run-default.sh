#!/usr/bin/env bash
# Quick start 1: set up, build, and run the default scene (the reduced hopper
# embedded in the binary, scenes/hopper-default.toml); extra arguments go to
# `kdem run` (for example --set output.dir=D).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/build.sh"
cd "$root"
exec "${KDEM_BUILD_DIR:-$root/build}/kdem" run "$@"
