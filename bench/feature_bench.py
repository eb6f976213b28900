#!/usr/bin/env python3
"""Only what a scene needs: frictionless vs frictional kernels on the same particles.

Runs one dense scene (spheres on a jittered lattice collapsing under gravity in a
walled quasi-2D box over a frozen floor) three ways, interleaved, best of
--repeat:

  frictional     mu = 0.86 between spheres, 0.3 on the walls (full kernels)
  frictionless   mu = 0 everywhere, kernels specialised to it (no shear history,
                 no wall history, no torques or spin integration)
  general        mu = 0 everywhere, run.specialize_kernels = false (the general
                 kernels that also serve frictional scenes)

and prints particle-steps per second, the engine's memory per particle (from
summary.json) and the ratios. "frictionless" and "general" have the same physics,
so their end states (output.final_data) must be byte-identical; the script checks
that and exits non-zero otherwise.

Standard-library Python 3 only. Usage:
  python3 bench/feature_bench.py --kdem build/kdem
  python3 bench/feature_bench.py --kdem build/kdem --particles 4000 --steps 2000 --repeat 3
  python3 bench/feature_bench.py --kdem build/kdem --data build-bench/hopper/prep-N10000-*/start.data
"""
import argparse
import json
import math
import os
import random
import subprocess
import sys
import tempfile

DENSITY = 6.0 / math.pi  # d = 1 -> m = 1


def write_scene_data(path, particles, width, depth, seed):
    """Frozen floor row plus mobile spheres on a jittered triangular lattice."""
    rng = random.Random(seed)
    rows = []
    nid = 1
    x = 0.5
    while x <= width - 0.5 + 1e-9:
        rows.append((nid, 2, 1.0, x, 0.5, 0.5 * depth))
        nid += 1
        x += 1.0
    spacing = 1.05
    per_row = int((width - 1.0) / spacing)
    mobile = 0
    row = 0
    while mobile < particles:
        y = 1.6 + row * spacing * math.sqrt(3) / 2
        offset = 0.5 * spacing * (row % 2)
        for k in range(per_row):
            px = 0.55 + offset + k * spacing + rng.uniform(-0.02, 0.02)
            if mobile >= particles or px > width - 0.55:
                continue
            rows.append((nid, 1, 1.0, px, y + rng.uniform(-0.02, 0.02), 0.5 * depth + rng.uniform(-0.05, 0.05)))
            nid += 1
            mobile += 1
        row += 1
    ytop = max(r[4] for r in rows) + 2.0
    with open(path, "w") as f:
        f.write("kdem feature_bench scene\n\n%d atoms\n2 atom types\n\n" % len(rows))
        f.write("-0.5 %.6f xlo xhi\n-1.0 %.6f ylo yhi\n-0.5 %.6f zlo zhi\n\nAtoms # sphere\n\n"
                % (width + 0.5, ytop, depth + 0.5))
        for r in rows:
            f.write("%d %d %.1f %.17g %.17g %.17g %.17g\n" % (r[0], r[1], r[2], DENSITY, r[3], r[4], r[5]))
    return len(rows)


SCENE = """[run]
dt = 1e-4
steps = {steps}
thermo_every = 100000000
specialize_kernels = {specialize}
[particles]
data = "{data}"
frozen_types = [2]
[contact]
kn = 2.0e5
gamma_n = 50.0
mu = {mu}
[gravity]
g = [0.0, -1.0, 0.0]
[[walls]]
plane = "x"
lo = 0.0
hi = {width}
mu = {mu_wall}
[[walls]]
plane = "z"
lo = 0.0
hi = {depth}
mu = {mu_wall}
[output]
dir = "{out}"
final_data = "final.data"
"""

CONFIGS = [
    ("frictional", 0.86, 0.3, "true"),
    ("frictionless", 0.0, 0.0, "true"),
    ("general", 0.0, 0.0, "false"),
]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kdem", required=True, help="path to the kdem binary")
    ap.add_argument("--particles", type=int, default=10000)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--width", type=float, default=48.0)
    ap.add_argument("--depth", type=float, default=1.2)
    ap.add_argument("--work", default=None, help="work folder (default: a temporary one)")
    ap.add_argument("--data", default=None,
                    help="use this LAMMPS data file (frozen type 2) instead of the generated lattice, e.g. the "
                         "settled hopper of hopper_bench.py: build-bench/hopper/prep-*/start.data")
    args = ap.parse_args()

    work = args.work or tempfile.mkdtemp(prefix="kdem-feature-bench-")
    os.makedirs(work, exist_ok=True)
    if args.data:
        data = os.path.abspath(args.data)
        with open(data) as f:
            n = next(int(line.split()[0]) for line in f if line.strip().endswith("atoms"))
    else:
        data = os.path.join(work, "scene.data")
        n = write_scene_data(data, args.particles, args.width, args.depth, 20240601)
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads), OMP_PROC_BIND="false")
    best = {}
    memory = {}
    for rep in range(args.repeat):
        for name, mu, mu_wall, specialize in CONFIGS:
            out = os.path.join(work, "%s-r%d" % (name, rep))
            scene = os.path.join(work, "%s.toml" % name)
            with open(scene, "w") as f:
                f.write(SCENE.format(steps=args.steps, specialize=specialize, data=data, mu=mu, mu_wall=mu_wall,
                                     width=args.width, depth=args.depth, out=out))
            r = subprocess.run([args.kdem, "run", scene], env=env, capture_output=True, text=True)
            if r.returncode != 0:
                sys.exit("kdem failed for %s:\n%s" % (name, r.stderr[-2000:]))
            with open(os.path.join(out, "summary.json")) as f:
                s = json.load(f)
            rate = s["particle_steps_per_second"]
            best[name] = max(best.get(name, 0.0), rate)
            memory[name] = s["memory_bytes_per_particle"]
            variant = s["features"]["kernel_variant"]
            print("[feature_bench] run %d/%d %-12s %.4g particle-steps/s  %s" % (rep + 1, args.repeat, name, rate,
                                                                                 variant), flush=True)

    identical = True
    for rep in range(args.repeat):
        a = open(os.path.join(work, "frictionless-r%d" % rep, "final.data"), "rb").read()
        b = open(os.path.join(work, "general-r%d" % rep, "final.data"), "rb").read()
        identical = identical and a == b

    print()
    what = ("%s, %d spheres" % (args.data, n)) if args.data else (
        "Dense collapsing pile, %d spheres (%d mobile)" % (n, args.particles))
    print("%s, %d steps, %d threads, best of %d" % (what, args.steps, args.threads, args.repeat))
    print("%-14s %16s %16s" % ("kernels", "particle-st/s", "bytes/particle"))
    print("-" * 48)
    for name, _, _, _ in CONFIGS:
        print("%-14s %16.4g %16.0f" % (name, best[name], memory[name]))
    print()
    print("speed frictionless / frictional       %.2f" % (best["frictionless"] / best["frictional"]))
    print("speed frictionless / general (mu=0)   %.2f" % (best["frictionless"] / best["general"]))
    print("memory frictionless / frictional      %.2f" % (memory["frictionless"] / memory["frictional"]))
    print("end state frictionless == general     %s" % ("yes (byte-identical final.data)" if identical else "NO"))
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
