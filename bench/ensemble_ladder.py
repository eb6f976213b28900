#!/usr/bin/env python3
"""Ensemble ladder: particle-steps per second against the number of replicas in one engine.

For each replica count R (default 1, 4, 16, 64, 256) runs a `kdem study` of R
hoppers of the seed's size (scenes/hopper-paper.toml: 48 x 460 x 1.2, about
10^4 spheres) as one batch (`study.batch_size = R`): one engine, one launch of
each kernel per step for all. Two kinds of rung:

  --pile SETTLED_H5   every replica drains that settled seed-size pile (a pile of
                      a kdem study of studies/seed-size.toml, say) for --time tau,
                      at its own opening (R openings evenly from 12 to 16 d, so the
                      replicas differ as a study's drains do); this is what a
                      study's batches of drains cost. Pass the pile's keys that
                      the replicas must match with --scene-set (e.g.
                      hopper.mu_wall=0.9).
  (no --pile)         every replica fills its own hopper (45,000 random centres,
                      about 10^4 kept; R seeds, study.share_settle = false) and
                      settles for --time tau: the spheres fall from their random
                      fill and contacts form at the floor, fewer contacts per
                      sphere than in a drain.

The throughput is study.json's execution.batches[0].particle_steps_per_second
(the engine's particle-steps over the batch's wall time; the fill, the pile
reading and the outputs excluded); for R = 1 (run alone) the replica's
summary.json particle_steps_per_second. Standard library only.

    python3 bench/ensemble_ladder.py --kdem build/kdem --replicas 1,4,16 --time 0.05
    python3 bench/ensemble_ladder.py --kdem build-cuda/kdem --pile piles/p0006_mu_wall0.9_seed1/settled.h5 \
        --scene-set hopper.mu_wall=0.9 --time 1.0 --json ladder.json

Prints one row per R: particles, steps, the list builds (the batch's build
events; R = 1: the replica's), each replica's own list builds (mean; a drain's
less its pile's, read from settled.h5 with h5py), particle-steps/s, the ratio to
R = 1, and the wall time of the whole study command; --json writes the rows.
`--replicas 1,8,32,fit --memory-mb MB` adds the rung of as many replicas as MB
of device memory holds by kdem study's batch memory rule (at most --fit-cap).

With --counts LIB (build/bench/libkdem_counts.so, bench/tools/kdem_counts.cpp)
each rung runs with that Kokkos Tools library loaded and a second table gives,
per R, what a step asks of the host: the kernel launches of an engine step
without and with a list build, and per step of the whole loop (the engine and
the hopper driver between steps) the launches, the fences and the copies
(device-to-host apart). Counts, not times: the library's callbacks slow the run,
so do not read the throughput of a counted ladder.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
# The most particles a rung's replica holds, as kdem study bounds it for its batch
# memory rule: the seed hopper's fill of 45,000 and the base of the rungs'
# smallest opening (12 d: 142 spheres).
SEED_PARTICLES_BOUND = 45142
ROOT = os.path.dirname(HERE)

FILL_STUDY = """[study]
name = "ensemble-ladder"
base = "{base}"
seeds = {replicas}
share_settle = false
batch_size = {replicas}
batch_memory_mb = 1000000
[scene.hopper]
settle_ke = 1e-300
settle_window = 0.0
settle_max_time = {time}
drain_max_time = 0.01
clog_time = 1000.0
sample_every = 100
packing_every = 0
field_every = 0
stress_every = 0
[sweep.hopper]
opening = [14.0]
[output]
dir = "S"
"""

PILE_STUDY = """[study]
name = "ensemble-ladder"
base = "{base}"
seeds = 1
share_settle = false
batch_size = {replicas}
batch_memory_mb = 1000000
[scene.hopper]
pile = "{pile}"
drain_max_time = {time}
clog_time = 1000.0
[sweep.hopper]
opening = [{openings}]
[output]
dir = "S"
"""


def run_rung(kdem, work, replicas, args):
    rung = os.path.join(work, "R%d" % replicas)
    shutil.rmtree(rung, ignore_errors=True)
    os.makedirs(rung)
    base = os.path.join(ROOT, "scenes", "hopper-paper.toml")
    with open(os.path.join(rung, "study.toml"), "w") as f:
        if args.pile:
            step = 4.0 / (replicas - 1) if replicas > 1 else 0.0
            openings = ", ".join(repr(12.0 + k * step if replicas > 1 else 14.0) for k in range(replicas))
            f.write(PILE_STUDY.format(base=base, replicas=replicas, time=args.time, pile=os.path.abspath(args.pile),
                                      openings=openings))
        else:
            f.write(FILL_STUDY.format(base=base, replicas=replicas, time=args.time))
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads))
    if args.counts:
        env.update(KOKKOS_PROFILE_LIBRARY=args.counts, KOKKOS_TOOLS_LIBS=args.counts,
                   KDEM_COUNTS_OUT=os.path.join(rung, "counts.json"))
    cmd = [kdem, "study", "study.toml"]
    for kv in args.scene_set:
        cmd += ["--set", "scene." + kv]
    t0 = time.time()
    with open(os.path.join(rung, "kdem.log"), "w") as log:
        r = subprocess.run(cmd, cwd=rung, env=env, stdout=log, stderr=subprocess.STDOUT)
    wall = time.time() - t0
    if r.returncode != 0:
        with open(os.path.join(rung, "kdem.log")) as f:
            sys.exit("kdem study (%d replicas) failed (%d):\n%s" % (replicas, r.returncode, f.read()[-3000:]))
    with open(os.path.join(rung, "S", "study.json")) as f:
        study = json.load(f)
    batches = study["execution"]["batches"]
    replica_root = os.path.join(rung, "S", "replicas")
    summaries = []
    for d in sorted(os.listdir(replica_root)):
        with open(os.path.join(replica_root, d, "summary.json")) as f:
            summaries.append(json.load(f))
    particles = sum(s["particles_initial"] for s in summaries)
    # Each replica's own list builds (a drain's count starts from its pile's).
    replica_builds = sum(s["list_builds"] for s in summaries) / len(summaries) - pile_builds(args.pile)
    if replicas == 1:
        s = summaries[0]
        rate, steps, builds = s["particle_steps_per_second"], s["steps"], s["list_builds"]
        if s.get("pile"):  # a drain from a pile counts the pile's settle steps too
            steps -= int(round(s["settle_time"] / s["dt"]))
    else:
        if len(batches) != 1 or batches[0]["replicas"] != replicas:
            sys.exit("expected one batch of %d replicas, got %s" % (replicas, json.dumps(batches)))
        rate, steps = batches[0]["particle_steps_per_second"], batches[0]["steps"]
        builds = batches[0]["list_builds"]
    row = {"replicas": replicas, "particles": particles, "steps": steps, "particle_steps_per_second": rate,
           "list_builds": builds, "replica_list_builds": replica_builds, "command_seconds": wall, "backend": study.get("backend"), "device": study.get("device")}
    if args.counts:
        row["counts"] = step_counts(os.path.join(rung, "counts.json"))
    return row


def pile_builds(pile):
    """The list builds a pile's settled state carries (its attribute list_builds; 0 without a pile)."""
    if not pile:
        return 0
    try:
        import h5py  # Debian's python3-h5py
    except ImportError:
        print("(no h5py: each replica's list builds include its pile's)", file=sys.stderr)
        return 0
    with h5py.File(pile, "r") as f:
        return int(f.attrs.get("list_builds", 0))


def fitting_replicas(memory_mb, particles):
    """Replicas of `particles` each that fit memory_mb by the study's batch memory rule (kdem study's
    auto batch size: 1536 bytes per particle, src/study/study.cpp kBatchBytesPerParticle)."""
    return max(1, int(memory_mb * 1048576.0 // (particles * 1536.0)))


def replica_counts(text, memory_mb, particles, cap):
    """--replicas: counts, and "fit" for as many as memory_mb holds (at most cap)."""
    counts = []
    for x in text.split(","):
        x = x.strip()
        if x == "fit":
            if memory_mb is None:
                sys.exit("--replicas fit needs --memory-mb (the device's free memory)")
            counts.append(min(cap, fitting_replicas(memory_mb, particles)))
        elif x:
            counts.append(int(x))
    if not counts or min(counts) < 1:
        sys.exit("--replicas: a list of positive counts (or fit), e.g. 1,8,32,fit")
    return sorted(set(counts))


def step_counts(path):
    """Per-step means from kdem_counts' JSON: engine steps without and with a list build, and whole steps."""
    with open(path) as f:
        c = json.load(f)

    def per_step(kind, key):
        return c[kind][key] / c[kind]["steps"] if c[kind]["steps"] else 0.0

    whole = {k: c["steps"][k] + c["rebuild_steps"][k] for k in ("steps", "launches", "fences", "copies_device_to_host")}
    copies = sum(c[kind][k] for kind in ("steps", "rebuild_steps")
                 for k in ("copies_device_to_host", "copies_host_to_device", "copies_device", "copies_host"))
    n = max(whole["steps"], 1)
    return {"engine_launches": per_step("engine_steps", "launches"),
            "engine_rebuild_launches": per_step("engine_rebuild_steps", "launches"),
            "rebuild_steps": c["rebuild_steps"]["steps"], "steps": whole["steps"],
            "launches": whole["launches"] / n, "fences": whole["fences"] / n,
            "copies": copies / n, "copies_device_to_host": whole["copies_device_to_host"] / n}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kdem", default=os.path.join(ROOT, "build", "kdem"))
    ap.add_argument("--work", default=os.path.join(ROOT, "build-bench", "ladder"))
    ap.add_argument("--replicas", default="1,4,16,64,256",
                    help="comma-separated replica counts; fit: as many as --memory-mb holds by the study's rule")
    ap.add_argument("--memory-mb", type=float, help="free device memory (MiB) for the fit rung")
    ap.add_argument("--fit-cap", type=int, default=512, help="at most this many replicas on the fit rung (its time)")
    ap.add_argument("--time", type=float, default=0.5, help="drain (with --pile) or settle time per replica (tau)")
    ap.add_argument("--pile", help="a settled seed-size pile (settled.h5) for every replica to drain")
    ap.add_argument("--scene-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scene key for every replica (kdem study --set scene.KEY=VALUE)")
    ap.add_argument("--threads", type=int, default=2, help="OMP_NUM_THREADS (CPU builds)")
    ap.add_argument("--json", help="write the rows to this file")
    ap.add_argument("--counts", metavar="LIB", help="count launches, fences and copies per step with this "
                    "Kokkos Tools library (build/bench/libkdem_counts.so)")
    args = ap.parse_args()
    kdem = os.path.abspath(args.kdem)
    if args.counts:
        args.counts = os.path.abspath(args.counts)
        if not os.path.exists(args.counts):
            sys.exit("no counting library at %s (cmake --build build --target kdem_counts)" % args.counts)
    if not os.path.exists(kdem):
        sys.exit("no kdem binary at %s (build it, or pass --kdem)" % kdem)
    counts = replica_counts(args.replicas, args.memory_mb, SEED_PARTICLES_BOUND, args.fit_cap)
    if args.memory_mb is not None:
        fit = fitting_replicas(args.memory_mb, SEED_PARTICLES_BOUND)
        print("fit rung: %d replicas of up to %d particles fit %.0f MiB (study rule); running %d" %
              (fit, SEED_PARTICLES_BOUND, args.memory_mb, min(fit, args.fit_cap)))
    work = os.path.abspath(args.work)
    os.makedirs(work, exist_ok=True)
    rows = []
    print("%9s %10s %7s %12s %10s %14s %9s %9s" % ("replicas", "particles", "steps", "list builds", "per rep.",
                                                  "p-steps/s", "vs R=1", "wall s"))
    for r in counts:
        row = run_rung(kdem, work, r, args)
        rows.append(row)
        first = rows[0]["particle_steps_per_second"]
        print("%9d %10d %7d %12d %10.1f %14.4g %9.2f %9.1f" %
              (r, row["particles"], row["steps"], row["list_builds"], row["replica_list_builds"],
               row["particle_steps_per_second"],
               row["particle_steps_per_second"] / first if first > 0 else 0, row["command_seconds"]), flush=True)
    print("backend %s, device %s" % (rows[0]["backend"], rows[0]["device"]))
    if args.counts:
        print("\nper step (counts): engine launches without / with a list build; whole loop: launches, fences, copies "
              "(device-to-host)")
        print("%9s %8s %8s %8s %9s %8s %8s %14s" % ("replicas", "engine", "rebuild", "builds", "steps", "launches",
                                                   "fences", "copies (d2h)"))
        for row in rows:
            k = row["counts"]
            print("%9d %8.2f %8.2f %8d %9d %8.3f %8.3f %7.3f (%.3f)" %
                  (row["replicas"], k["engine_launches"], k["engine_rebuild_launches"], k["rebuild_steps"], k["steps"],
                   k["launches"], k["fences"], k["copies"], k["copies_device_to_host"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"time_tau": args.time, "pile": args.pile, "scene_set": args.scene_set, "threads": args.threads,
                       "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
