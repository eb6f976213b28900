#!/bin/bash
# tools/kdem_silo_view.py (docs/study.md, "From 2D to 3D"): the cutaway figure
# of a made-up silo run.h5 (parameters, final state, velocity field as kdem
# writes them) is written, a slot run and a missing run are refused by name.
# Usage: silo_view_check.sh SOURCE_DIR PYTHON
set -u
src=$1
python=$2
tool="$src/tools/kdem_silo_view.py"
"$python" -c "import h5py, matplotlib" 2>/dev/null || { echo "silo_view_check: no h5py or matplotlib: skipped"; exit 77; }
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "silo_view_check: $*"; exit 1; }
"$python" - "$dir" <<'PY'
import h5py, numpy as np, os, sys
d = sys.argv[1]
rng = np.random.default_rng(1)
for name, orifice in (("silo", "circle"), ("slot", "slot")):
    os.makedirs(os.path.join(d, name))
    with h5py.File(os.path.join(d, name, "run.h5"), "w") as f:
        p = f.create_group("parameters")
        for k, v in (("width", 10.0), ("depth", 10.0), ("diameter", 1.0), ("opening", 5.0), ("mu_wall", 0.3)):
            p.attrs[k] = v
        p.attrs["orifice"] = orifice
        n = 300
        f["final_state/x"] = rng.random((n, 3)) * [10, 8, 10]
        f["final_state/v"] = rng.normal(size=(n, 3))
        f["final_state/type"] = np.where(np.arange(n) < 50, 2, 1)
        for k in ("speed", "vx", "vy"):
            f["field/" + k] = rng.random((12, 10))
        f["field"].attrs["cell"] = 1.0
PY
"$python" "$tool" --out "$dir/view.png" "$dir/silo" || fail "exit $? on a silo run"
[ -s "$dir/view.png" ] || fail "no figure written"
ls "$dir"/*.part.png >/dev/null 2>&1 && fail "a partial figure was left"
"$python" "$tool" "$dir/silo" && [ -s "$dir/silo/silo_view.png" ] || fail "no default figure in the run folder"
err=$("$python" "$tool" "$dir/slot" 2>&1) && fail "a slot run was accepted"
grep -q 'not circle' <<<"$err" || fail "unclear error for a slot run: $err"
err=$("$python" "$tool" "$dir/none" 2>&1) && fail "a missing run was accepted"
grep -q 'run.h5' <<<"$err" || fail "unclear error for a missing run: $err"
echo "silo_view_check: all checks passed"
