#!/usr/bin/env bash
# Quick start 1: set up, build, and run the default scene.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/build.sh"
cd "$root"
exec "${KDEM_BUILD_DIR:-$root/build}/kdem" run "$root/scenes/default.toml" "$@"
