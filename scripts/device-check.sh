#!/usr/bin/env bash
# The GPU check (docs/gpu.md "Device check"), in two halves, for the CUDA build
# (BACKEND cuda, the default) or the HIP build (hip).
#
#   bash scripts/device-check.sh [BACKEND] prepare [SEED_STUDY_DIR [REPLICA]]
#     Here, on the build machine (the CPU half). Needs build/kdem with its test
#     executables (bash scripts/test.sh) and the GPU build (bash scripts/build.sh
#     --cuda or --hip). Gathers into build-BACKEND/device-check/ what a bare GPU
#     machine (no network, no Debian packages) needs: the GPU kdem and its two GPU
#     test executables (stripped), the shared libraries they load (ldd, less glibc
#     and, for CUDA, the driver's libcuda; ROCm's user-space runtime travels), and
#     the CPU reference outputs of this build, the same for either backend (made
#     once: a kit of the other backend with the same build/kdem and arguments
#     lends its own):
#       - scripts/compare-backends.sh's scenes (a tiny hopper, a tiny batched
#         study, a tiny study with shared piles);
#       - the replica batch of Replicas.EachReplicaEqualsItsSingleRun on the
#         OpenMP and Serial backends (backend-state/*.txt);
#       - with SEED_STUDY_DIR (a finished kdem study of studies/seed-size.toml):
#         one seed-size drain, REPLICA (default mu_wall0.9_opening14.0_seed1, a = 14) from its
#         shared pile, rerun here by this build;
#       - the ensemble ladder on the CPU (bench/ensemble_ladder.py, 1, 4, 16 replicas);
#       - the 3D silo rung: scenes/silo-3d.toml (about 76,000 spheres with its
#         base) filled, settled for 0.4 tau and drained for 0.2 tau.
#     Packs the kit into build-BACKEND/device-check.tar.xz, the one path to carry,
#     and prints the size of what travels (at most 64 MiB with the working tree).
#
#   bash scripts/device-check.sh [BACKEND] run OUT
#     On the GPU machine, from the repository root with
#     build-BACKEND/device-check.tar.xz carried (unpacked there first). In at
#     most 8 minutes: the GPU and driver; kdem version; the GPU kernel and
#     replica suites; the GPU's replica batch against the CPU's; the
#     CPU-against-GPU comparison of every output; the ensemble ladder (1, 8, 32
#     seed-size drains and as many as the GPU's free memory holds by kdem study's
#     batch memory rule, at most 256); the 3D silo rung, timed and compared; the
#     seed-size drain, timed and compared. Writes
#     OUT/report.md (and the logs beside it); exit 0 when every check passed.
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
backend=cuda
case ${1:-} in cuda | hip) backend=$1; shift ;; esac
suffix=$([ $backend = cuda ] && echo Cuda || echo HIP)  # the test executables' backend
gpu_tree=build-$backend
kit=$root/$gpu_tree/device-check
ladder_time=0.2  # tau of settle per replica on each rung (2000 steps at dt 1e-4)

die() { echo "device-check: $*" >&2; exit 2; }

# Every shared library the binaries load, but glibc's and the driver's (CUDA's
# libcuda). The HIP runtime also opens libamd_comgr.so.2 (the code-object
# manager) at run time; with the LLVM, z3 and ICU it loads that is 234 MB here
# (48 MB as xz -6), past the 64 MiB that travel with everything else, so like
# libcuda it is the GPU machine's own (its ROCm's): `run` checks that it loads.
gather_libraries() {
  mkdir -p "$kit/lib"
  ldd "$kit"/bin/real/* | awk '/=> \// {print $3}' | sort -u | while read -r lib; do
    case $(basename "$lib") in
      libc.so* | libm.so* | libpthread.so* | libdl.so* | librt.so* | ld-linux* | libcuda.so* | libresolv.so*) ;;
      *) cp -L "$lib" "$kit/lib/" ;;
    esac
  done
}

prepare() {
  for f in build/kdem build/tests/test_replicas_OpenMP build/tests/test_replicas_Serial; do
    [ -x "$root/$f" ] || die "no $f: build and test the CPU tree first (bash scripts/test.sh)"
  done
  for f in kdem tests/test_kernels_$suffix tests/test_replicas_$suffix; do
    [ -x "$root/$gpu_tree/$f" ] || die "no $gpu_tree/$f: build the $backend tree first (bash scripts/build.sh --$backend)"
  done
  rm -rf "$kit"
  mkdir -p "$kit/bin/real"
  cp "$root/$gpu_tree/kdem" "$root/$gpu_tree/tests/test_kernels_$suffix" "$root/$gpu_tree/tests/test_replicas_$suffix" \
    "$kit/bin/real/"
  strip --strip-unneeded "$kit"/bin/real/*
  gather_libraries
  # bin/NAME runs bin/real/NAME with the kit's libraries, which nothing else
  # there (python3 with its own libraries) sees.
  for f in "$kit"/bin/real/*; do
    printf '#!/bin/sh\nhere=$(dirname "$(readlink -f "$0")")\nLD_LIBRARY_PATH="$here/../lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" exec "$here/real/%s" "$@"\n' \
      "$(basename "$f")" > "$kit/bin/$(basename "$f")"
    chmod +x "$kit/bin/$(basename "$f")"
  done
  prepare_reference "$@"
  pack_kit
}

# The kit travels as one xz archive (the HIP kit's 59 MiB of binaries and
# libraries pack into 17), beside the working tree, within the 64 MiB that travel.
pack_kit() {
  local tree kit_bytes packed
  rm -f "$kit.tar.xz"
  tar -C "$root/$gpu_tree" -cf - device-check | xz -T2 -6 > "$kit.tar.xz.part" || die "cannot pack $kit"
  mv "$kit.tar.xz.part" "$kit.tar.xz"
  tree=$(cd "$root" && git ls-files -co --exclude-standard -z | du -cb --files0-from=- 2>/dev/null | tail -1 | cut -f1)
  kit_bytes=$(du -sb "$kit" | cut -f1)
  packed=$(stat -c %s "$kit.tar.xz")
  echo "device-check: $gpu_tree/device-check holds $((kit_bytes / 1048576)) MiB, packed into" \
    "$gpu_tree/device-check.tar.xz: $((packed / 1048576)) MiB; with the working tree's $((tree / 1048576)) MiB," \
    "$(((packed + tree) / 1048576)) MiB travel (limit 64)"
  [ $((packed + tree)) -le $((64 * 1048576)) ] || die "too large to travel"
}

# On the GPU machine: the carried archive unpacked in place (a kit already there
# from an earlier call is kept when it is the archive's).
unpack_kit() {
  [ -f "$kit.tar.xz" ] || return 0
  if [ -f "$kit/packed-from" ] && [ "$(cat "$kit/packed-from")" = "$(cksum < "$kit.tar.xz")" ]; then return 0; fi
  rm -rf "$kit"
  # python3's tarfile, for a machine without xz (the run half needs python3 anyway)
  python3 -c 'import sys, tarfile; tarfile.open(sys.argv[1]).extractall(sys.argv[2])' "$kit.tar.xz" "$root/$gpu_tree" ||
    die "cannot unpack $kit.tar.xz"
  cksum < "$kit.tar.xz" > "$kit/packed-from"
}

# The CPU half's reference outputs (and the seed drain's inputs) in the kit: the
# same for either backend, so they are copied from the other backend's kit when
# that kit's stamp (build/kdem's checksum and these arguments) is this one's.
prepare_reference() {
  local seed_study=${1:-} replica=${2:-mu_wall0.9_opening14.0_seed1} stamp other
  stamp="$(sha256sum "$root/build/kdem" | cut -d' ' -f1) $seed_study $replica"
  other=$root/build-$([ $backend = cuda ] && echo hip || echo cuda)/device-check
  if [ -f "$other/reference/stamp" ] && [ "$(cat "$other/reference/stamp")" = "$stamp" ]; then
    echo "== CPU reference: the same as $(basename "$(dirname "$other")")'s kit (same build/kdem, same arguments) =="
    cp -r "$other/reference" "$kit/reference"
    [ -d "$other/seed" ] && cp -r "$other/seed" "$kit/seed"
    return 0
  fi
  mkdir -p "$kit/reference/backend-state"
  echo "== CPU reference: scripts/compare-backends.sh's scenes =="
  bash "$root/scripts/compare-backends.sh" reference "$root/build/kdem" "$kit/reference/compare" || exit 1
  echo "== CPU reference: the replica batch on OpenMP and Serial =="
  for b in OpenMP Serial; do
    KDEM_TEST_STATE_DIR="$kit/reference/backend-state" OMP_NUM_THREADS=2 "$root/build/tests/test_replicas_$b" \
      --gtest_filter=Replicas.EachReplicaEqualsItsSingleRun > "$kit/reference/replicas-$b.log" 2>&1 ||
      die "test_replicas_$b failed (log: $kit/reference/replicas-$b.log)"
  done
  cmp "$kit/reference/backend-state/OpenMP.txt" "$kit/reference/backend-state/Serial.txt" ||
    die "the CPU backends disagree on the replica batch"
  if [ -n "$seed_study" ]; then prepare_seed_drain "$seed_study" "$replica"; fi
  echo "== CPU reference: the 3D silo rung =="
  run_silo "$root/build/kdem" "$kit/reference/silo" || die "the 3D silo rung failed on the CPU ($kit/reference/silo.log)"
  echo "== CPU ensemble ladder =="
  /usr/bin/python3 "$root/bench/ensemble_ladder.py" --kdem "$root/build/kdem" --replicas 1,4,16 --time $ladder_time \
    $(ladder_pile_args) --work "$root/build-bench/ladder-cpu" --json "$kit/reference/ladder-cpu.json" || exit 1
  echo "$stamp" > "$kit/reference/stamp"
}

# One seed-size drain from its study's shared pile, by this build: the replica's
# overrides from replica.json, its pile beside them.
prepare_seed_drain() {
  local study=$1 name=$2 dir
  dir=$(ls -d "$study/replicas/${name}"* 2>/dev/null | head -1)
  [ -n "$dir" ] && [ -f "$dir/replica.json" ] || die "no replica $name in $study/replicas"
  mkdir -p "$kit/seed"
  /usr/bin/python3 - "$dir/replica.json" "$study" "$kit/seed" <<'PY' || die "cannot read $dir/replica.json"
import json, os, shutil, sys
rep = json.load(open(sys.argv[1]))
kit = sys.argv[3]
out = []
for o in rep["overrides"]:
    key, value = o.split("=", 1)
    if key == "hopper.pile":
        pile = json.loads(value)
        src = pile if os.path.isabs(pile) else os.path.join(os.path.dirname(os.path.abspath(sys.argv[2])), pile)
        shutil.copy(src, os.path.join(kit, "settled.h5"))
        continue
    if key == "output.dir":
        continue
    out.append(o)
open(os.path.join(kit, "overrides.txt"), "w").write("\n".join(out) + "\n")
open(os.path.join(kit, "name.txt"), "w").write(rep["name"] + "\n")
PY
  echo "== CPU reference: seed-size drain $(cat "$kit/seed/name.txt") (minutes on 2 cores) =="
  run_seed_drain "$root/build/kdem" "$kit/reference/seed" || die "the seed-size drain failed on the CPU"
}

# run_silo KDEM OUT_DIR [SECONDS]: the 3D silo rung, run from the kit's folder with
# a relative scene path (the path is in the outputs), killed after SECONDS if given.
run_silo() {
  local kdem=$1 out=$2 limit=${3:-0}
  rm -rf "$out"
  (cd "$kit" && OMP_NUM_THREADS=${OMP_NUM_THREADS:-2} timeout "$limit" "$kdem" run ../../scenes/silo-3d.toml \
    --set hopper.settle_max_time=0.4 --set hopper.drain_max_time=0.2 --set output.dir="\"$out\"" \
    --set output.checkpoint_every=0) > "$out.log" 2>&1 && rm -f "$out/initial.data"  # 7 MB, not compared
}

# run_seed_drain KDEM OUT_DIR [SECONDS]: the drain, in the kit's seed/ folder with
# relative paths (the scene's path is in the outputs), killed after SECONDS if given.
run_seed_drain() {
  local kdem=$1 out=$2 limit=${3:-0} args=()
  while read -r o; do [ -n "$o" ] && args+=(--set "$o"); done < "$kit/seed/overrides.txt"
  rm -rf "$out"
  (cd "$kit/seed" && OMP_NUM_THREADS=${OMP_NUM_THREADS:-2} timeout "$limit" "$kdem" run ../../../scenes/hopper-paper.toml \
    "${args[@]}" --set hopper.pile=settled.h5 --set output.dir="\"$out\"" --set output.checkpoint_every=0) > "$out.log" 2>&1
}

# The ladder's rungs drain the carried seed pile (with the replica's keys but its
# opening and seed), or fill and settle when no pile was carried.
ladder_pile_args() {
  [ -f "$kit/seed/settled.h5" ] || return 0
  printf -- '--pile %s' "$kit/seed/settled.h5"
  grep -v -e '^hopper.opening=' -e '^run.seed=' "$kit/seed/overrides.txt" | while read -r o; do
    [ -n "$o" ] && printf -- ' --scene-set %s' "$o"
  done
}

# The GPU's free memory in MiB (nvidia-smi or rocm-smi), empty when neither says.
gpu_free_mb() {
  if [ $backend = cuda ]; then
    nvidia-smi --query-gpu=memory.free --format=csv,noheader,nounits 2>/dev/null | head -1 | tr -dc '0-9'
  else
    rocm-smi --showmeminfo vram --csv 2>/dev/null |
      awk -F, 'NR == 2 && $2 + 0 > 0 && $3 + 0 > 0 { printf "%d", ($2 - $3) / 1048576 }'
  fi
}

gpu_run() {
  local out=$1 failed=0 start=$SECONDS
  local deadline=$((SECONDS + ${KDEM_DEVICE_CHECK_SECONDS:-480}))  # 8 minutes in all
  # limit CAP: seconds for the next stage, at most CAP and what is left (at least 1)
  limit() { local l=$((deadline - SECONDS)); [ "$l" -gt "$1" ] && l=$1; [ "$l" -lt 1 ] && l=1; echo "$l"; }
  unpack_kit
  [ -x "$kit/bin/kdem" ] || die "no $kit/bin/kdem: run '$0 $backend prepare' on the build machine and carry $gpu_tree/device-check.tar.xz"
  mkdir -p "$out"
  local report=$out/report.md
  step() { echo "- $1: $2" >> "$report"; echo "device-check: $1: $2"; }
  {
    echo "# kdem device check, $(date -u +%FT%TZ)"
    echo
    echo '```'
    if [ $backend = cuda ]; then
      nvidia-smi --query-gpu=name,driver_version,memory.total,compute_cap --format=csv 2>&1
    else
      rocm-smi --showproductname --showdriverversion --showmeminfo vram 2>&1 || echo "(no rocm-smi here: kdem version names the GPU)"
    fi
    "$kit/bin/kdem" version 2>&1
    echo '```'
    echo
  } > "$report"
  if [ $backend = hip ] && ! python3 -c 'import ctypes; ctypes.CDLL("libamd_comgr.so.2")' 2>/dev/null; then
    step "GPU" "this machine's ROCm has no libamd_comgr.so.2, which the HIP runtime opens and the kit does not carry (docs/gpu.md): nothing else was run"
    return 1
  fi
  if ! "$kit/bin/kdem" version > /dev/null 2>&1; then
    step "GPU" "the $backend build cannot start on this machine (above): nothing else was run"
    return 1
  fi
  for t in kernels replicas; do
    if KDEM_TEST_STATE_DIR="$out" timeout "$(limit 150)" "$kit/bin/test_${t}_$suffix" > "$out/test_$t.log" 2>&1; then
      step "test_${t}_$suffix" "passed ($(grep -c '^\[       OK' "$out/test_$t.log") tests)"
    else
      step "test_${t}_$suffix" "FAILED (test_$t.log)"; failed=1
    fi
  done
  if [ ! -s "$out/$suffix.txt" ]; then
    step "replica batch" "not written (Replicas.EachReplicaEqualsItsSingleRun did not finish; test_replicas.log)"; failed=1
  elif cmp -s "$out/$suffix.txt" "$kit/reference/backend-state/OpenMP.txt"; then
    step "replica batch" "the GPU's equals the CPU's (OpenMP and Serial) byte for byte"
  else
    step "replica batch" "DIFFERS from the CPU's ($suffix.txt against reference/backend-state/OpenMP.txt)"; failed=1
  fi
  if timeout "$(limit 150)" bash "$root/scripts/compare-backends.sh" check "$kit/bin/kdem" "$kit/reference/compare" "$out/compare-run" \
    > "$out/compare.log" 2>&1; then
    step "CPU against GPU outputs" "$(tail -1 "$out/compare.log")"
  else
    step "CPU against GPU outputs" "DIFFER or failed (compare.log)"; failed=1
  fi
  cp "$out/compare-run/compare.txt" "$out/compare.txt" 2>/dev/null
  rm -rf "$out/compare-run"
  # The ensemble rung: 1, 8 and 32 seed-size drains, and as many as the GPU's free
  # memory holds by the study's batch memory rule (at most 256, for the time).
  local free_mb
  free_mb=$(gpu_free_mb)
  local fit=()
  [ -n "$free_mb" ] && fit=(--memory-mb "$free_mb" --fit-cap 256)
  if timeout "$(limit 150)" python3 "$root/bench/ensemble_ladder.py" --kdem "$kit/bin/kdem" --time $ladder_time \
    --replicas "1,8,32${free_mb:+,fit}" ${fit[@]+"${fit[@]}"} \
    $(ladder_pile_args) --work /tmp/kdem-ladder --json "$out/ladder-gpu.json" > "$out/ladder.log" 2>&1; then
    step "ensemble ladder" "done (ladder.log)"
    { echo; echo '```'; cat "$out/ladder.log"; echo '```'; } >> "$report"
  else
    step "ensemble ladder" "FAILED or timed out (ladder.log)"; failed=1
  fi
  # timed_rung NAME LABEL RUNNER SECONDS: RUNNER (run_silo or run_seed_drain) by
  # the GPU build into /tmp/kdem-NAME, timed, then its outputs against the CPU's
  # (reference/NAME).
  timed_rung() {
    local name=$1 label=$2 runner=$3 t0=$SECONDS
    if "$runner" "$kit/bin/kdem" "/tmp/kdem-$name" "$(limit "$4")"; then
      cp "/tmp/kdem-$name.log" "$out/$name.log"
      step "$label" "$((SECONDS - t0)) s; $(grep -m1 'particle-steps/s' "/tmp/kdem-$name.log" | sed 's/^ *//')"
      if python3 "$root/scripts/compare_runs.py" "$kit/reference/$name" "/tmp/kdem-$name" > "$out/$name-compare.log" 2>&1; then
        step "$label against the CPU" "$(tail -1 "$out/$name-compare.log")"
      else
        step "$label against the CPU" "DIFFERS ($(tail -1 "$out/$name-compare.log"); $name-compare.log)"; failed=1
      fi
    else
      cp "/tmp/kdem-$name.log" "$out/$name.log" 2>/dev/null
      step "$label" "FAILED or timed out ($name.log)"; failed=1
    fi
  }
  timed_rung silo "3D silo rung" run_silo 90
  if [ -f "$kit/seed/settled.h5" ]; then
    timed_rung seed "seed-size drain $(cat "$kit/seed/name.txt")" run_seed_drain 120
  else
    step "seed-size drain" "not carried (prepare without a seed study)"
  fi
  step "total" "$((SECONDS - start)) s, $([ $failed = 0 ] && echo 'every check passed' || echo 'some checks FAILED')"
  return $failed
}

case ${1:-} in
  prepare) shift; prepare "$@" ;;
  run) [ $# -eq 2 ] || die "usage: $0 run OUT"; gpu_run "$2" ;;
  *) echo "usage: $0 [cuda|hip] prepare [SEED_STUDY_DIR [REPLICA]] | [cuda|hip] run OUT" >&2; exit 2 ;;
esac
