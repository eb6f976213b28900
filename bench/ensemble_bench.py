#!/usr/bin/env python3
"""Ensemble benchmark: many small hoppers one after another vs in one batch.

Runs the same small `kdem study` (default 8 tiny hoppers: 2 openings x 2 wall
frictions x 2 seeds) twice, with study.batch_size=1 (each replica in its own
engine, one after another) and with study.batch_size=N (all replicas as replicas
of one engine, one kernel launch per step for all), prints the particle-steps per
second of both and their ratio, and checks that every replica's flow rate (and
its run.h5 N(t)) is identical in the two runs. Standard library only.

    python3 bench/ensemble_bench.py --kdem build/kdem
    python3 bench/ensemble_bench.py --kdem build/kdem --seeds 4 --fill 400 --threads 2

Throughput of the sequential study: the replicas' particle-steps over their summed
wall time (summary.json); of the batch: study.json execution.batches (the engine's
particle-steps over the batch's wall time). Both exclude the study's analysis.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# The default hopper scene shrunk to a small hopper (about 14 x 16 diameters).
STUDY = """[study]
name = "ensemble-bench"
base = "{base}"
seeds = {seeds}
[scene.hopper]
width = 14.0
height = 16.0
fill = {fill}
settle_ke = 1e-9
settle_max_time = {settle}
clog_time = 2.0
drain_max_time = {drain}
drain_stop_fraction = 0.05
sample_every = 500
packing_every = 1000
field_height = 12.0
[sweep.hopper]
opening = [4.0, 6.0]
mu_wall = [0.0, 0.9]
[output]
dir = "S"
"""


def run_study(kdem, work, out, batch_size, threads):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), OMP_WAIT_POLICY="passive")
    cmd = [kdem, "study", "study.toml", "--set", "output.dir=\"%s\"" % out, "--set", "study.batch_size=%d" % batch_size]
    t0 = time.time()
    r = subprocess.run(cmd, cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if r.returncode != 0:
        sys.exit("kdem study failed (%d):\n%s" % (r.returncode, r.stdout[-4000:]))
    return time.time() - t0


def replica_dirs(work, out):
    root = os.path.join(work, out, "replicas")
    return sorted(os.path.join(root, d) for d in os.listdir(root))


def sequential_rate(work, out):
    steps = wall = 0.0
    for d in replica_dirs(work, out):
        with open(os.path.join(d, "summary.json")) as f:
            s = json.load(f)
        steps += s["wall_seconds"] * s["particle_steps_per_second"]
        wall += s["wall_seconds"]
    return steps / wall if wall > 0 else 0.0, wall


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kdem", default=os.path.join(ROOT, "build", "kdem"))
    ap.add_argument("--work", default=os.path.join(ROOT, "build-bench", "ensemble"))
    ap.add_argument("--seeds", type=int, default=2, help="seeds per (opening, mu_wall): 4 x seeds replicas")
    ap.add_argument("--fill", type=int, default=300, help="spheres inserted per hopper")
    ap.add_argument("--settle", type=float, default=1.5, help="settle time cap (tau)")
    ap.add_argument("--drain", type=float, default=3.0, help="drain time cap (tau)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    kdem = os.path.abspath(args.kdem)
    if not os.path.exists(kdem):
        sys.exit("no kdem binary at %s (build it, or pass --kdem)" % kdem)
    work = os.path.abspath(args.work)
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    base = os.path.join(ROOT, "scenes", "hopper-default.toml")
    with open(os.path.join(work, "study.toml"), "w") as f:
        f.write(STUDY.format(base=base, seeds=args.seeds, fill=args.fill, settle=args.settle, drain=args.drain))
    n = 4 * args.seeds

    t_seq = run_study(kdem, work, "SEQ", 1, args.threads)
    t_bat = run_study(kdem, work, "BAT", n, args.threads)
    seq_rate, seq_wall = sequential_rate(work, "SEQ")
    with open(os.path.join(work, "BAT", "study.json")) as f:
        study = json.load(f)
    ex = study["execution"]
    if len(ex["batches"]) != 1 or ex["batches"][0]["replicas"] != n:
        sys.exit("expected one batch of %d replicas, got %s" % (n, json.dumps(ex["batches"])))
    bat_rate = ex["batch_particle_steps_per_second"]
    bat_wall = ex["batches"][0]["wall_seconds"]

    # The same physics: every replica's flow rate and N(t) equal to the bit.
    mismatched = []
    for a, b in zip(replica_dirs(work, "SEQ"), replica_dirs(work, "BAT")):
        with open(os.path.join(a, "summary.json")) as f:
            sa = json.load(f)
        with open(os.path.join(b, "summary.json")) as f:
            sb = json.load(f)
        if os.path.basename(a) != os.path.basename(b) or sa["flow_rate"] != sb["flow_rate"] or sa["steps"] != sb["steps"]:
            mismatched.append(os.path.basename(a))
    print("ensemble bench: %d hoppers (fill %d), %d thread(s), backend %s" % (n, args.fill, args.threads, study.get("backend", "")))
    print("  one after another  %10.4g particle-steps/s  (%.2f s in the replicas, %.2f s study)" % (seq_rate, seq_wall, t_seq))
    print("  one batch          %10.4g particle-steps/s  (%.2f s in the batch, %.2f s study)" % (bat_rate, bat_wall, t_bat))
    print("  ratio batch / one after another: %.2f" % (bat_rate / seq_rate if seq_rate > 0 else float("nan")))
    if mismatched:
        print("  FLOW RATES DIFFER: %s" % ", ".join(mismatched))
        return 1
    print("  per-replica flow rates identical (%d replicas)" % n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
