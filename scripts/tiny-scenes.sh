#!/bin/bash
# Writes the tests' tiny scenes, the raw strings kTinyHopperScene and kTinyStudy
# of tests/tiny_hopper.hpp, to DIR/base.toml and DIR/study.toml: the shell checks
# (scripts/compare-backends.sh, tests/step_counts_check.sh) run the very scenes
# the C++ tests read, from their one definition.
#   bash scripts/tiny-scenes.sh PYTHON DIR
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 PYTHON DIR" >&2; exit 2; }
root=$(cd "$(dirname "$0")/.." && pwd)
python=$1
dir=$2
mkdir -p "$dir"
for scene in kTinyHopperScene:base.toml kTinyStudy:study.toml; do
  "$python" -c 'import re, sys
m = re.search(sys.argv[2] + r" = R\"\((.*?)\)\";", open(sys.argv[1]).read(), re.S)
if not m:
    sys.exit("tiny-scenes: no raw string %s in %s" % (sys.argv[2], sys.argv[1]))
print(m.group(1), end="")' "$root/tests/tiny_hopper.hpp" "${scene%%:*}" > "$dir/${scene#*:}.tmp"
  mv "$dir/${scene#*:}.tmp" "$dir/${scene#*:}"
done
