#!/bin/bash
# What a step asks of the host (docs/performance.md "What a step asks of the
# host"), counted by the Kokkos Tools library bench/tools/kdem_counts.cpp on the
# tiny hopper (tests/tiny_hopper.hpp) run alone and on 8 tiny hoppers filled,
# settled and drained as one batch (the tiny study, 8 seeds, one engine):
#   - an engine step without a list build launches exactly the step's kernels
#     (initial_integrate, pair_forces, finish_forces; a batch also zeroes its
#     per-replica overlaps) and copies nothing;
#   - a step with a list build launches each rebuild kernel once per build (one
#     launch for all the replicas it rebuilds) and makes at most a fixed number
#     of copies (the history map's, the bounds', the build's plan and report);
#   - the driver (the hopper protocol: measurements, progress) adds launches or
#     copies to at most 1 step in 40: a per-step copy cannot hide in it.
# Usage: step_counts_check.sh SOURCE_DIR KDEM COUNTS_LIBRARY PYTHON
set -u
src=$1
kdem=$2
lib=$3
python=$4
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "step_counts_check: $*"; exit 1; }
[ -f "$lib" ] || fail "no counting library at $lib"
bash "$src/scripts/tiny-scenes.sh" "$python" "$dir" || fail "could not write the tiny scenes"
export OMP_NUM_THREADS=2
counted() {  # counted OUT ARGS...: kdem ARGS in $dir with the counting library loaded
  local out=$1; shift
  (cd "$dir" && KOKKOS_PROFILE_LIBRARY="$lib" KOKKOS_TOOLS_LIBS="$lib" KDEM_COUNTS_OUT="$dir/$out" \
    "$kdem" "$@" > "$dir/$out.log" 2>&1) || { tail -5 "$dir/$out.log"; fail "kdem $* failed"; }
  [ -f "$dir/$out" ] || fail "kdem $* wrote no counts (was the library loaded?)"
}
counted alone.json run base.toml --set output.dir=alone
counted batch.json study study.toml --set study.seeds=8 --set 'sweep.hopper.opening=[5.0]' \
  --set 'sweep.hopper.mu_wall=[0.3]' --set study.share_settle=false --set study.batch_size=8 \
  --set output.dir=batch

"$python" - "$dir/alone.json" "$dir/batch.json" <<'PY' || exit 1
import json, sys

STEP = {"reduce kdem::initial_integrate", "reduce kdem::pair_forces", "reduce kdem::finish_forces"}
BATCH_STEP = STEP | {"for kdem::replica_overlap_reset"}
# Each once per list build (a failed history insert retries history_save).
REBUILD = {
    "for kdem::history_save", "for kdem::replica_bounds", "for kdem::bin_count", "for kdem::bin_copy_count",
    "scan kdem::bin_scan", "for kdem::bin_cursor", "for kdem::bin_fill", "for kdem::bin_sort_within",
    "for kdem::replica_ends", "for kdem::gather_particles", "for kdem::gather_back", "for kdem::mark_build_position",
    "for kdem::wall_reach", "for kdem::pair_count", "scan kdem::pair_scan", "for kdem::pair_totals",
    "for kdem::pair_fill", "for kdem::pair_slack", "for kdem::gather_init", "for kdem::gather_count",
    "scan kdem::gather_scan", "for kdem::gather_own", "for kdem::gather_partner", "for kdem::gather_sort",
    "for kdem::gather_codes", "for kdem::history_restore", "for kdem::rebuild_plan_reset",
}
REBUILD_BATCH = REBUILD
# A segment resize (kernels/segments.hpp, relayout_pairs): at most once per build.
RESIZE = {"for kdem::relayout_inert", "for kdem::relayout_pairs", "for kdem::relayout_gather", "for kdem::relayout_rows"}
# Per build: the bounds and the report read back, the plan, members and grids
# sent, and the history map's clears and failed_insert().
COPIES_PER_BUILD = 10

errors = []

def signature(labels):  # as kdem_counts writes it: sorted labels, each once
    return ", ".join(sorted(labels))


def check(name, path, step_labels, rebuild_labels):
    d = json.load(open(path))
    plain, engine, rebuild = d["steps"], d["engine_steps"], d["engine_rebuild_steps"]
    # A study runs each replica's fill alone and then the batch: both kinds occur.
    kinds = {signature(STEP), signature(step_labels)}
    n = engine["steps_by_signature"].get(signature(step_labels), 0)
    if n < 1000 or rebuild["steps"] < 3:
        errors.append(f"{name}: only {n} plain steps of the expected kind and {rebuild['steps']} rebuild steps")
        return
    other = {k: v for k, v in engine["steps_by_signature"].items() if k not in kinds}
    if other:
        errors.append(f"{name}: engine steps without a list build launched {other}, want only {sorted(kinds)}")
    copies = sum(engine[k] for k in ("copies_device_to_host", "copies_host_to_device", "copies_device", "copies_host"))
    if copies or engine["fences"]:
        errors.append(f"{name}: engine steps without a list build made {copies} copies and {engine['fences']} fences")
    builds = rebuild["steps"]
    rl = rebuild["launches_by_label"]
    for label, count in rl.items():
        if label in step_labels and label not in STEP:
            continue  # batch steps only: some of the builds were the fills' alone
        if label in step_labels:
            if count != builds:
                errors.append(f"{name}: {label} ran {count} times in {builds} rebuild steps")
        elif label.startswith("for Kokkos::"):
            continue  # the history map's clears, the bins' fill
        elif label in RESIZE:
            if count > builds:
                errors.append(f"{name}: {label} ran {count} times in {builds} builds, want at most once per build")
        elif label == "for kdem::history_save":
            # history_save retries a failed insert.
            if count < builds or count > 2 * builds:
                errors.append(f"{name}: history_save ran {count} times in {builds} builds")
        elif label not in rebuild_labels:
            errors.append(f"{name}: a list build launched {label} ({count} in {builds} builds), not a rebuild kernel")
        elif count != builds:
            errors.append(f"{name}: {label} ran {count} times in {builds} builds, want once per build")
    rcopies = sum(rebuild[k] for k in ("copies_device_to_host", "copies_host_to_device", "copies_device", "copies_host"))
    resizes = rl.get("for kdem::relayout_rows", 0)  # each sends the new segment starts
    if rcopies > COPIES_PER_BUILD * builds + resizes:
        errors.append(f"{name}: {rcopies} copies in {builds} rebuild steps and {resizes} resizes "
                      f"(at most {COPIES_PER_BUILD} per build and 1 per resize)")
    # The whole loop: the driver's work lands on few steps.
    busy = plain["steps"] - sum(plain["steps_by_signature"].get(k, 0) for k in kinds)
    copying = plain["steps"] - plain["steps_by_copies"].get("0", 0)
    for what, k in (("launched more than the engine", busy), ("copied", copying)):
        if k * 40 > plain["steps"]:
            errors.append(f"{name}: {k} of {plain['steps']} steps without a list build {what} (at most 1 in 40)")
    print(f"step_counts_check: {name}: {n} steps, {len(step_labels)} launches each, {copies} copies in all; "
          f"{builds} list builds, {rebuild['launches'] / builds:.1f} launches and {rcopies / builds:.1f} copies each; "
          f"driver work on {busy} steps, copies on {copying}")

check("alone", sys.argv[1], STEP, REBUILD)
check("batch of 8", sys.argv[2], BATCH_STEP, REBUILD_BATCH)
if errors:
    print("\n".join("step_counts_check: " + e for e in errors))
    sys.exit(1)
PY
