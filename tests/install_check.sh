#!/usr/bin/env bash
# `cmake --install` puts kdem and its plotting scripts under a prefix, and the
# installed binary runs the installed scripts (the build tree's binary runs the
# source tree's). KDEM_PYTHON=echo prints the command kdem would run.
#   install_check.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1 source=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cmake --install "$build" --prefix "$work/prefix" >/dev/null
mkdir "$work/out" && touch "$work/out/run.h5"
cd "$work"
installed=$(KDEM_PYTHON=echo "$work/prefix/bin/kdem" plot out)
expected="$work/prefix/share/kdem/tools/kdem_plot.py out"
[ "$installed" = "$expected" ] || { echo "installed kdem ran '$installed', expected '$expected'"; exit 1; }
for s in kdem_plot.py kdem_accuracy_plot.py kdem_study_plot.py; do
  [ -x "$work/prefix/share/kdem/tools/$s" ] || { echo "$s not installed"; exit 1; }
done
in_tree=$(KDEM_PYTHON=echo "$build/kdem" plot out)
[ "$in_tree" = "$source/tools/kdem_plot.py out" ] || { echo "build-tree kdem ran '$in_tree'"; exit 1; }
echo "install check: ok"
