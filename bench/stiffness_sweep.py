#!/usr/bin/env python3
"""Stiffness sweep: kn from 2e5 to 2e9 at the advised dt (run.dt = "auto").

For each kn, through the kdem binary with generated scenes and --set:
  * a head-on collision of two unit spheres (d = 1, m = 1) at relative speed 1:
    the measured restitution against the dimensionless reference of the same law
    (tests/contact_util.hpp: e depends on kn, gamma_n, meff, R*, v only through
    beta = gamma_n sqrt(R*) D^(3/2) / v, D the Hertz peak overlap);
  * an elastic, frictionless dense box (125 unit spheres, gaps 0.05, random
    velocities) over the same simulated time: the largest relative deviation of the
    total energy (kinetic + rotational + Hertz pair and wall energy) over the dump
    frames, the step count and the wall seconds.
Standard library only. Usage:
  python3 bench/stiffness_sweep.py --kdem build/kdem [--gamma-n 50] [--time 0.4] [--out table.md]
"""
import argparse
import json
import math
import os
import random
import subprocess
import sys
import tempfile

SWEEP = [2e5, 2e6, 2e7, 2e8, 2e9]
UNIT_DENSITY = 6.0 / math.pi
HERTZ = 2.0 * math.sqrt(math.pi) * math.gamma(1.4) / math.gamma(0.9)  # 2.9432752


def write_data(path, spheres, box):
    """spheres: list of (x, y, z, vx, vy, vz, wx, wy, wz), d = 1, unit mass."""
    lines = ["kdem stiffness sweep", "", "%d atoms" % len(spheres), "1 atom types", ""]
    for lo, hi, name in zip(box[0], box[1], ("xlo xhi", "ylo yhi", "zlo zhi")):
        lines.append("%r %r %s" % (lo, hi, name))
    lines += ["", "Atoms # sphere", ""]
    for i, s in enumerate(spheres):
        lines.append("%d 1 1.0 %r %r %r %r" % (i + 1, UNIT_DENSITY, s[0], s[1], s[2]))
    lines += ["", "Velocities", ""]
    for i, s in enumerate(spheres):
        lines.append("%d %r %r %r %r %r %r" % ((i + 1,) + tuple(s[3:9])))
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def run_kdem(kdem, scene, sets, cwd):
    cmd = [kdem, "run", scene] + [a for s in sets for a in ("--set", s)]
    r = subprocess.run(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if r.returncode != 0:
        sys.exit("kdem failed (%d): %s\n%s" % (r.returncode, " ".join(cmd), r.stdout))
    out = [s.split("=", 1)[1] for s in sets if s.startswith("output.dir=")][0]
    with open(os.path.join(cwd, out, "summary.json")) as f:
        return json.load(f)


def read_dump(path):
    frames, lines = [], open(path).read().split("\n")
    k = 0
    while k < len(lines):
        if lines[k] != "ITEM: TIMESTEP":
            k += 1
            continue
        n = int(lines[k + 3])
        rows = [list(map(float, l.split())) for l in lines[k + 9:k + 9 + n]]
        frames.append(rows)
        k += 9 + n
    return frames


def reference_restitution(beta, n=40000):
    """x'' = -(5/4) x^1.5 - beta x^0.5 x', x(0) = 0, x'(0) = 1 (RK4); e = -x'(end)."""
    h = HERTZ / n

    def acc(x, u):
        return -math.sqrt(x) * (1.25 * x + beta * u) if x > 0 else 0.0

    x, u = 0.0, 1.0
    for _ in range(50 * n):
        a1, x1 = acc(x, u), u
        a2, x2 = acc(x + 0.5 * h * x1, u + 0.5 * h * a1), u + 0.5 * h * a1
        a3, x3 = acc(x + 0.5 * h * x2, u + 0.5 * h * a2), u + 0.5 * h * a2
        a4, x4 = acc(x + h * x3, u + h * a3), u + h * a3
        x, u = x + h / 6 * (x1 + 2 * x2 + 2 * x3 + x4), u + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        if x <= 0:
            return -u
    raise RuntimeError("reference did not end")


def box_energy(rows, kn, length):
    e = 0.0
    for r in rows:
        e += 0.5 * (r[5] ** 2 + r[6] ** 2 + r[7] ** 2) + 0.05 * (r[8] ** 2 + r[9] ** 2 + r[10] ** 2)
        for c in (2, 3, 4):
            d = min(r[c], length - r[c])
            if d < 0.5:
                e += 0.4 * kn * math.sqrt(0.5) * (0.5 - d) ** 2.5
    for i in range(len(rows)):
        xi = rows[i]
        for j in range(i + 1, len(rows)):
            xj = rows[j]
            dx, dy, dz = xi[2] - xj[2], xi[3] - xj[3], xi[4] - xj[4]
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < 1.0:
                e += 0.4 * kn * 0.5 * (1.0 - math.sqrt(r2)) ** 2.5
    return e


SCENE = """[run]
dt = "auto"
[particles]
data = "%s"
[contact]
kn = 2e5
gamma_n = 0.0
mu = 0.0
[output]
dir = "out"
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kdem", default="build/kdem")
    ap.add_argument("--gamma-n", type=float, default=50.0, help="damping of the collision (the study's 50)")
    ap.add_argument("--time", type=float, default=0.4, help="simulated time of the dense box")
    ap.add_argument("--out", help="also write the table (markdown) here")
    a = ap.parse_args()
    kdem = os.path.abspath(a.kdem)
    work = tempfile.mkdtemp(prefix="kdem-stiffness-")
    # The pair: a gap of 0.02 puts the contact onset at an arbitrary phase of a step.
    write_data(os.path.join(work, "pair.data"),
               [(-0.51, 0, 0, 0.5, 0, 0, 0, 0, 0), (0.51, 0, 0, -0.5, 0, 0, 0, 0, 0)], ([-5] * 3, [5] * 3))
    rng = random.Random(4242)
    box, spheres = 1.1 + 4 * 1.05, []
    for i in range(5):
        for j in range(5):
            for k in range(5):
                spheres.append((0.55 + 1.05 * i, 0.55 + 1.05 * j, 0.55 + 1.05 * k)
                               + tuple(rng.gauss(0, 1) for _ in range(6)))
    write_data(os.path.join(work, "box.data"), spheres, ([0] * 3, [box] * 3))
    with open(os.path.join(work, "pair.toml"), "w") as f:
        f.write(SCENE % "pair.data")
    with open(os.path.join(work, "box.toml"), "w") as f:
        f.write(SCENE % "box.data" + "".join('[[walls]]\nplane = "%s"\nlo = 0.0\nhi = %r\n' % (p, box)
                                             for p in "xyz"))
    head = ("| kn | dt (pair) | t_c (pair) | steps/contact | e kdem | e reference | e diff "
            "| box dt | box steps | max dE/E0 | box wall s |")
    table = [head, "|---" * (head.count("|") - 1) + "|"]
    for kn in SWEEP:
        sets = ["contact.kn=%r" % kn, "contact.gamma_n=%r" % a.gamma_n, "run.time=0.1",
                "output.dir=pair_%g" % kn, "output.final_data=final.data"]
        s = run_kdem(kdem, "pair.toml", sets, work)
        vel = {}
        with open(os.path.join(work, "pair_%g" % kn, "final.data")) as f:
            txt = f.read().split("Velocities")[1].split("\n")
        for l in txt:
            p = l.split()
            if len(p) == 7:
                vel[int(p[0])] = float(p[1])
        e_kdem = vel[2] - vel[1]
        dmax = (5 * 0.5 / (4 * kn * 0.5)) ** 0.4
        beta = a.gamma_n * 0.5 * dmax ** 1.5
        e_ref = reference_restitution(beta)
        # The box: elastic, frictionless, walls.
        sets = ["contact.kn=%r" % kn, "run.time=%r" % a.time, "output.dir=box_%g" % kn,
                "output.dump=traj.dump"]
        probe = run_kdem(kdem, "box.toml", sets + ["run.time=%r" % (a.time / 1e3)], work)
        every = max(1, int(a.time / probe["dt"] / 40))
        b = run_kdem(kdem, "box.toml", sets + ["output.dump_every=%d" % every], work)
        frames = read_dump(os.path.join(work, "box_%g" % kn, "traj.dump"))
        e0 = box_energy(frames[0], kn, box)
        drift = max(abs(box_energy(fr, kn, box) - e0) / e0 for fr in frames)
        row = "| %.0e | %.4e | %.4e | %.1f | %.8f | %.8f | %+.2e | %.4e | %d | %.2e | %.2f |" % (
            kn, s["dt"], s["contact_time"], s["contact_time"] / s["dt"], e_kdem, e_ref, e_kdem - e_ref,
            b["dt"], b["steps"], drift, b["wall_seconds"])
        table.append(row)
        print("\n".join(table) if len(table) == 3 else row, flush=True)
    if a.out:
        with open(a.out, "w") as f:
            f.write("\n".join(table) + "\n")


if __name__ == "__main__":
    main()
