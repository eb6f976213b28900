#!/usr/bin/env python3
"""Throughput benchmark: a settled, draining quasi-2D hopper in kdem and LAMMPS.

Step 1 (prepare, cached in the work dir): place the spheres on a jittered lattice
above a frozen base, settle them in kdem on a temporary floor (y = 0.5) until the
kinetic energy per mobile particle is small, and write the start state as a LAMMPS
data file (optionally after a kdem warm-up of the drain).
Step 2 (benchmark): from that file, without the floor and with an outlet at
y < -5, run the same number of steps in kdem (OMP_NUM_THREADS=1 and 2) and LAMMPS
(serial and mpirun -np 2), time the run phase, and print particle-steps per second
and the ratios kdem/LAMMPS.

Only the Python standard library is used. See bench/README.md.
"""

import argparse
import datetime
import hashlib
import json
import math
import os
import random
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

DENSITY = 6.0 / math.pi  # d = 1 -> m = 1
PREPARE_VERSION = 1  # bump when the placement/settling procedure changes (invalidates the cache)

# ----------------------------------------------------------------------------
# scene geometry


def scene_params(args):
    """Everything that defines the physics (and the prepared state)."""
    return {
        "width": 48.0,
        "depth": 1.2,
        "opening": args.opening,
        "diameter": 1.0,
        "density": DENSITY,
        "kn": 2.0e5,
        "kt": 2.0 / 7.0 * 2.0e5,  # LAMMPS NULL
        "gamma_n": 50.0,
        "gamma_t": 0.0,
        "mu": 0.86,
        "mu_wall": args.mu_wall,  # front/back planes z = 0, depth
        "mu_side": args.mu_side,  # side walls x = 0, width
        "dt": 1.0e-4,
        "skin": 0.2,
        "g": 1.0,
        "base_spacing": 0.25,
        "floor_y": 0.5,  # temporary floor (settling only): tops of the base spheres
        "outlet_y": args.outlet_y,
        "box_ylo": -10.0,
        "lattice_spacing": 1.05,
        "lattice_jitter": 0.02,
        "z_jitter": 0.05,
    }


def base_positions(p):
    """Frozen base row: centres at y=0, z=depth/2, x = k * spacing over [0, width],
    keeping the centres with |x - width/2| >= opening/2 + d/2 (the gap between the
    base spheres' edges is then exactly the opening)."""
    out = []
    n = int(round(p["width"] / p["base_spacing"]))
    for k in range(n + 1):
        x = k * p["base_spacing"]
        if abs(x - 0.5 * p["width"]) >= 0.5 * p["opening"] + 0.5 * p["diameter"] - 1e-9:
            out.append((x, 0.0, 0.5 * p["depth"]))
    return out


def lattice_positions(p, n, seed):
    """n mobile spheres on a jittered triangular lattice (nearest-neighbour spacing
    1.05, rows 1.05*sqrt(3)/2 apart, odd rows shifted by half a spacing) above the
    floor: no two overlap (spacing - 2 * jitter > d) and none touches a wall. A
    triangular lattice is close to the settled packing, so the pile does not
    collapse (as a square lattice does) and settles quickly."""
    rng = random.Random(seed)
    s, jit, d = p["lattice_spacing"], p["lattice_jitter"], p["diameter"]
    margin = 0.5 * d + jit + 0.03
    ncol = int(math.floor((p["width"] - 2 * margin) / s)) + 1
    x0 = 0.5 * p["width"] - 0.5 * (ncol - 1) * s
    y0 = p["floor_y"] + 0.5 * d + jit + 0.03
    pitch = s * math.sqrt(3.0) / 2.0
    out = []
    row = 0
    while len(out) < n:
        odd = row % 2 == 1
        shift = 0.5 * s if odd else 0.0
        cols = ncol if x0 + shift + (ncol - 1) * s <= p["width"] - margin else ncol - 1
        for col in range(cols):
            if len(out) == n:
                break
            x = x0 + shift + col * s + rng.uniform(-jit, jit)
            y = y0 + row * pitch + rng.uniform(-jit, jit)
            z = 0.5 * p["depth"] + rng.uniform(-p["z_jitter"], p["z_jitter"])
            out.append((x, y, z))
        row += 1
    return out


# ----------------------------------------------------------------------------
# LAMMPS data files (atom_style sphere)


def read_data(path):
    """Returns (box, atoms, vels): box = [[lo, hi]] * 3, atoms = {id: (type, diam,
    dens, x, y, z)}, vels = {id: (vx, vy, vz, wx, wy, wz)}."""
    box = [[0.0, 0.0] for _ in range(3)]
    atoms, vels = {}, {}
    section = None
    with open(path) as f:
        next(f)
        for line in f:
            s = line.split("#")[0].strip()
            if not s:
                continue
            if s[0].isalpha():
                section = s.split()[0]
                continue
            w = s.split()
            if section is None:
                for d, name in enumerate(("xlo", "ylo", "zlo")):
                    if len(w) >= 4 and w[2] == name:
                        box[d] = [float(w[0]), float(w[1])]
            elif section == "Atoms":
                atoms[int(w[0])] = (int(w[1]), float(w[2]), float(w[3]), float(w[4]), float(w[5]), float(w[6]))
            elif section == "Velocities":
                vels[int(w[0])] = tuple(float(c) for c in w[1:7])
    return box, atoms, vels


def write_data(path, box, atoms, vels=None, title="hopper_bench data file (atom_style sphere)"):
    ntypes = max((a[0] for a in atoms.values()), default=1)
    lines = [title, "", "%d atoms" % len(atoms), "%d atom types" % max(ntypes, 2), ""]
    for d, name in enumerate(("xlo xhi", "ylo yhi", "zlo zhi")):
        lines.append("%r %r %s" % (box[d][0], box[d][1], name))
    lines += ["", "Atoms # sphere", ""]
    for i in sorted(atoms):
        t, dia, den, x, y, z = atoms[i]
        lines.append("%d %d %r %r %r %r %r" % (i, t, dia, den, x, y, z))
    if vels:
        lines += ["", "Velocities", ""]
        for i in sorted(atoms):
            v = vels.get(i, (0.0,) * 6)
            lines.append("%d %r %r %r %r %r %r" % ((i,) + tuple(v)))
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(tmp, path)


def fit_box(p, atoms):
    """Box for the drain: x and z a little wider than the walls, y from box_ylo to
    just above the highest sphere (LAMMPS boundary f f f needs every atom inside)."""
    ytop = max(a[4] for a in atoms.values()) + 2.0
    return [[-0.5, p["width"] + 0.5], [p["box_ylo"], ytop], [-0.5, p["depth"] + 0.5]]


# ----------------------------------------------------------------------------
# kdem


def kdem_scene(p, data, outdir, steps, thermo_every, floor, outlet, final_data):
    lines = [
        "# generated by bench/hopper_bench.py",
        "[run]",
        "dt = %r" % p["dt"],
        "steps = %d" % steps,
        "thermo_every = %d" % thermo_every,
        "[particles]",
        "data = %s" % json.dumps(data),
        "frozen_types = [2]",
        "[contact]",
        "kn = %r" % p["kn"],
        "kt = %r" % p["kt"],
        "gamma_n = %r" % p["gamma_n"],
        "gamma_t = %r" % p["gamma_t"],
        "mu = %r" % p["mu"],
        "[gravity]",
        "g = [0.0, %r, 0.0]" % (-p["g"]),
        "[neighbor]",
        "skin = %r" % p["skin"],
        "[[walls]]",
        'plane = "x"',
        "lo = 0.0",
        "hi = %r" % p["width"],
        "mu = %r" % p["mu_side"],
        "[[walls]]",
        'plane = "z"',
        "lo = 0.0",
        "hi = %r" % p["depth"],
        "mu = %r" % p["mu_wall"],
    ]
    if floor:
        lines += ["[[walls]]", 'plane = "y"', "lo = %r" % p["floor_y"]]
    if outlet:
        lines += ["[outlet]", "below_y = %r" % p["outlet_y"]]
    lines += ["[output]", "dir = %s" % json.dumps(outdir)]
    if final_data:
        lines.append("final_data = %s" % json.dumps(final_data))
    return "\n".join(lines) + "\n"


KDEM_LINE = re.compile(r"\[run\] step (\d+)/(\d+) t=\S+ N=(\d+) KE=(\S+)")


KDEM_ENV = {}  # extra environment of the kdem runs (--omp-wait-policy)


def run_kdem(kdem, scene_path, threads, log_path, timeout=None):
    env = dict(os.environ)
    env.update(KDEM_ENV)
    env["OMP_NUM_THREADS"] = str(threads)
    env.setdefault("OMP_PROC_BIND", "false")
    with open(log_path, "w") as log:
        t0 = time.perf_counter()
        r = subprocess.run([kdem, "run", scene_path], stdout=log, stderr=subprocess.STDOUT, env=env,
                           cwd=os.path.dirname(scene_path), timeout=timeout)
        elapsed = time.perf_counter() - t0
    text = open(log_path).read()
    if r.returncode != 0:
        raise RuntimeError("kdem failed (rc %d), see %s:\n%s" % (r.returncode, log_path, text[-2000:]))
    thermo = [(int(m.group(1)), int(m.group(3)), float(m.group(4))) for m in KDEM_LINE.finditer(text)]
    return thermo, elapsed


# ----------------------------------------------------------------------------
# preparation (cached)


def log(msg):
    print("[hopper_bench] " + msg, flush=True)


def prepare(args, p):
    key = dict(p, prepare_version=PREPARE_VERSION, particles=args.particles, seed=args.seed, settle_ke=args.settle_ke,
               settle_chunk=args.settle_chunk, settle_max=args.settle_max, warmup_steps=args.warmup_steps)
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:10]
    prep = os.path.join(args.work, "prep-N%d-%s" % (args.particles, digest))
    start = os.path.join(prep, "start.data")
    meta_path = os.path.join(prep, "prepare.json")
    if os.path.exists(start) and os.path.exists(meta_path) and not args.force_prepare:
        meta = json.load(open(meta_path))
        log("using the prepared state in %s" % prep)
        return start, meta
    os.makedirs(prep, exist_ok=True)
    t_prep = time.perf_counter()

    base = base_positions(p)
    mobile = lattice_positions(p, args.particles, args.seed)
    atoms = {}
    for k, (x, y, z) in enumerate(mobile):
        atoms[k + 1] = (1, p["diameter"], p["density"], x, y, z)
    for k, (x, y, z) in enumerate(base):
        atoms[len(mobile) + k + 1] = (2, p["diameter"], p["density"], x, y, z)
    box = fit_box(p, atoms)
    box[1][1] += 5.0
    initial = os.path.join(prep, "initial.data")
    write_data(initial, box, atoms)
    log("placed %d mobile + %d base spheres (lattice top y = %.1f) -> %s"
        % (len(mobile), len(base), max(c[1] for c in mobile), initial))

    # Settle in chunks on the temporary floor until KE per mobile particle < settle_ke.
    thermo_every = 1000
    chunk = max(thermo_every, (args.settle_chunk // thermo_every) * thermo_every)
    current = initial
    settle_log = []
    done, steps = False, 0
    ke_per = float("nan")
    for c in range(int(math.ceil(args.settle_max / chunk))):
        d = os.path.join(prep, "settle-%03d" % c)
        os.makedirs(d, exist_ok=True)
        scene = os.path.join(d, "scene.toml")
        with open(scene, "w") as f:
            f.write(kdem_scene(p, current, os.path.join(d, "out"), chunk, thermo_every, floor=True,
                               outlet=False, final_data="final.data"))
        thermo, wall = run_kdem(args.kdem, scene, args.prep_threads, os.path.join(d, "kdem.log"))
        steps += chunk
        current = os.path.join(d, "out", "final.data")
        ke = thermo[-1][2] if thermo else float("nan")
        ke_per = ke / len(mobile)
        settle_log.append({"chunk": c, "steps_total": steps, "ke": ke, "ke_per_particle": ke_per, "wall_s": wall})
        log("settle chunk %d: %d steps (t = %.1f), KE/particle = %.3g (target %.3g), %.0f s"
            % (c, steps, steps * p["dt"], ke_per, args.settle_ke, wall))
        prev = settle_log[-2]["ke_per_particle"] if len(settle_log) > 1 else float("inf")
        if c + 1 >= args.settle_min_chunks:
            if ke_per < args.settle_ke:
                done = True
                break
            # With gamma_t = 0 the tangential contact springs are undamped, so the KE of a
            # static pile does not decay to zero: it levels off near 1e-3 per sphere (the
            # same in LAMMPS). Accept a plateau within 10x of the target.
            if ke_per < 10 * args.settle_ke and ke_per > 0.7 * prev:
                log("KE has levelled off (undamped tangential vibration, gamma_t = 0): settled")
                done = True
                break
    if not done:
        log("WARNING: KE/particle %.3g still above %.3g after %d settling steps; using that state"
            % (ke_per, args.settle_ke, steps))
    box_s, atoms_s, vels_s = read_data(current)
    settled = os.path.join(prep, "settled.data")
    write_data(settled, fit_box(p, atoms_s), atoms_s, vels_s, title="hopper_bench settled pile (atom_style sphere)")
    ys = [a[4] for a in atoms_s.values() if a[0] == 1]
    log("settled pile: %d mobile spheres, top y = %.2f -> %s" % (len(ys), max(ys), settled))

    start_src = settled
    warm = None
    if args.warmup_steps > 0:
        d = os.path.join(prep, "warmup")
        os.makedirs(d, exist_ok=True)
        scene = os.path.join(d, "scene.toml")
        with open(scene, "w") as f:
            f.write(kdem_scene(p, settled, os.path.join(d, "out"), args.warmup_steps, thermo_every,
                               floor=False, outlet=True, final_data="final.data"))
        thermo, wall = run_kdem(args.kdem, scene, args.prep_threads, os.path.join(d, "kdem.log"))
        summ = json.load(open(os.path.join(d, "out", "summary.json")))
        warm = {"steps": args.warmup_steps, "removed": summ.get("particles_removed"), "wall_s": wall}
        log("warm-up drain: %d steps, %s particles removed, %.0f s" % (args.warmup_steps, warm["removed"], wall))
        start_src = os.path.join(d, "out", "final.data")
    _, atoms_w, vels_w = read_data(start_src)
    write_data(start, fit_box(p, atoms_w), atoms_w, vels_w, title="hopper_bench drain start (atom_style sphere)")
    nmob = sum(1 for a in atoms_w.values() if a[0] == 1)
    meta = {
        "key": key,
        "settle": settle_log,
        "settle_steps": steps,
        "settled_ke_per_particle": ke_per,
        "settled_reached_target": done,
        "warmup": warm,
        "mobile": nmob,
        "base": sum(1 for a in atoms_w.values() if a[0] == 2),
        "top_y": max(a[4] for a in atoms_w.values() if a[0] == 1),
        "prepare_wall_s": time.perf_counter() - t_prep,
        "kdem": os.path.abspath(args.kdem),
    }
    with open(meta_path, "w") as f:
        json.dump(meta, f, indent=2)
    log("prepared in %.0f s: %s" % (meta["prepare_wall_s"], start))
    return start, meta


# ----------------------------------------------------------------------------
# LAMMPS


def lammps_input(p, data, steps, evaporate_every, seed, thermo, balance):
    kn, g = p["kn"], p["g"]
    wall = "%r NULL %r %r %%r 0" % (kn, p["gamma_n"], p["gamma_t"])
    lines = [
        "# generated by bench/hopper_bench.py",
        "units lj",
        "atom_style sphere",
        "boundary f f f",
        "newton off",
        "comm_modify vel yes",
        "read_data %s" % data,
        "group mobile type 1",
        "group base type 2",
        "neighbor %r bin" % p["skin"],
        "neigh_modify delay 0 every 1 check yes exclude group base base",
        "pair_style gran/hertz/history %r NULL %r %r %r 0" % (kn, p["gamma_n"], p["gamma_t"], p["mu"]),
        "pair_coeff * *",
        "timestep %r" % p["dt"],
        "fix freeze base freeze",
        "fix integ mobile nve/sphere",
        "fix grav mobile gravity %r vector 0 -1 0" % g,
        "fix wz mobile wall/gran hertz/history %s zplane 0.0 %r" % (wall % p["mu_wall"], p["depth"]),
        "fix wx mobile wall/gran hertz/history %s xplane 0.0 %r" % (wall % p["mu_side"], p["width"]),
        "region outlet block INF INF INF %r INF INF units box" % p["outlet_y"],
        "fix evap mobile evaporate %d 100000 outlet %d" % (evaporate_every, seed),
        "compute rot mobile erotate/sphere",
        "thermo_style custom step atoms ke c_rot",
        "thermo_modify lost ignore norm no flush yes",
        "thermo %d" % thermo,
    ]
    if balance:
        lines.append("balance 1.05 shift xy 20 1.02")
    lines.append("run %d" % steps)
    return "\n".join(lines) + "\n"


LOOP = re.compile(r"Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms")
SECTION = re.compile(r"^(Pair|Neigh|Comm|Output|Modify|Other)\s*\|\s*(\S+)\s*\|\s*(\S+)\s*\|\s*(\S+)\s*\|"
                     r"\s*(\S*)\s*\|\s*(\S+)", re.M)


def parse_lammps_log(text, steps):
    m = LOOP.search(text)
    if not m:
        raise RuntimeError("no 'Loop time' line in the LAMMPS log")
    out = {"seconds": float(m.group(1)), "procs": int(m.group(2)), "steps": int(m.group(3)),
           "final_atoms": int(m.group(4))}
    # thermo table: after the 'Step Atoms KinEng c_rot' header, until 'Loop time'
    head = re.search(r"^\s*Step\s+Atoms\s+KinEng\s+c_rot\s*$", text, re.M)
    rows = []
    if head:
        for line in text[head.end():m.start()].splitlines():
            w = line.split()
            if len(w) == 4:
                try:
                    rows.append((int(w[0]), int(w[1]), float(w[2]) + float(w[3])))
                except ValueError:
                    pass
    out["thermo"] = rows
    grid = re.search(r"(\d+ by \d+ by \d+) MPI processor grid", text)
    out["proc_grid"] = grid.group(1) if grid else None
    nb = re.search(r"Neighbor list builds = (\d+)", text)
    out["list_builds"] = int(nb.group(1)) if nb else None
    db = re.search(r"Dangerous builds = (\d+)", text)
    out["dangerous_builds"] = int(db.group(1)) if db else None
    out["breakdown"] = {s.group(1): {"avg": float(s.group(3)), "max": float(s.group(4)),
                                     "pct": float(s.group(6))} for s in SECTION.finditer(text)}
    return out


def mean_count(rows, steps, final):
    """Mean particle count over the run from (step, count) samples (trapezoid)."""
    pts = [(s, n) for s, n in rows]
    if not pts:
        return float(final)
    if pts[-1][0] < steps:
        pts.append((steps, final))
    acc = 0.0
    for (s0, n0), (s1, n1) in zip(pts, pts[1:]):
        acc += 0.5 * (n0 + n1) * (s1 - s0)
    span = pts[-1][0] - pts[0][0]
    return acc / span if span > 0 else float(pts[0][1])


# ----------------------------------------------------------------------------
# benchmark runs


def bench_kdem(args, p, start, threads, rep, initial_count, precision="double"):
    d = os.path.join(args.work, "runs", "kdem-%st%d-r%d" % ("" if precision == "double" else precision + "-",
                                                             threads, rep))
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    scene = os.path.join(d, "scene.toml")
    with open(scene, "w") as f:
        f.write(kdem_scene(p, start, os.path.join(d, "out"), args.steps, args.thermo_kdem,
                           floor=False, outlet=True, final_data=None).replace(
                               "[run]\n", '[run]\nprecision = "%s"\n' % precision, 1))
    thermo, elapsed = run_kdem(args.kdem, scene, threads, os.path.join(d, "kdem.log"))
    s = json.load(open(os.path.join(d, "out", "summary.json")))
    if s.get("status") != "ok":
        raise RuntimeError("kdem run failed: %s" % s.get("error"))
    secs = s["wall_seconds"]
    mean_n = s["particle_steps_per_second"] * secs / max(s["steps"], 1)
    return {
        "code": "kdem" if precision == "double" else "kdem-" + precision, "precision": precision,
        "parallel": "%d thread%s" % (threads, "s" if threads > 1 else ""), "workers": threads,
        "repeat": rep, "steps": s["steps"], "seconds": secs, "process_seconds": elapsed,
        "mean_particles": mean_n, "initial_particles": s.get("particles_initial", initial_count),
        "final_particles": s["particles"], "removed": s["particles_removed"],
        "particle_steps_per_second": s["particle_steps_per_second"], "list_builds": s.get("list_builds"),
        "reported_threads": s.get("threads"), "final_ke": thermo[-1][2] if thermo and thermo[-1][0] == s["steps"] else None,
        "ke_series": [(st, ke) for st, _, ke in thermo], "dir": d,
    }


def bench_lammps(args, p, start, ranks, rep, initial_count):
    d = os.path.join(args.work, "runs", "lammps-np%d-r%d" % (ranks, rep))
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    inp = os.path.join(d, "in.hopper")
    with open(inp, "w") as f:
        f.write(lammps_input(p, start, args.steps, args.evaporate_every, args.seed + 17, args.thermo_lammps,
                             args.lmp_balance))
    cmd = [args.lmp, "-in", inp, "-log", os.path.join(d, "log.lammps"), "-screen", "none"]
    if ranks > 1:
        cmd = [args.mpirun] + shlex.split(args.mpirun_args) + ["-np", str(ranks)] + cmd
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = "1"
    t0 = time.perf_counter()
    with open(os.path.join(d, "stdout.txt"), "w") as out:
        r = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=d, env=env)
    elapsed = time.perf_counter() - t0
    text = open(os.path.join(d, "log.lammps")).read() if os.path.exists(os.path.join(d, "log.lammps")) else ""
    if r.returncode != 0 or "Loop time" not in text:
        tail = (text or open(os.path.join(d, "stdout.txt")).read())[-2000:]
        raise RuntimeError("LAMMPS failed (rc %d): %s\n%s" % (r.returncode, " ".join(cmd), tail))
    L = parse_lammps_log(text, args.steps)
    mean_n = mean_count([(s, n) for s, n, _ in L["thermo"]], L["steps"], L["final_atoms"])
    secs = L["seconds"]
    return {
        "code": "LAMMPS", "parallel": "%d rank%s" % (ranks, "s" if ranks > 1 else ""), "workers": ranks,
        "repeat": rep, "steps": L["steps"], "seconds": secs, "process_seconds": elapsed,
        "mean_particles": mean_n, "initial_particles": initial_count, "final_particles": L["final_atoms"],
        "removed": initial_count - L["final_atoms"],
        "particle_steps_per_second": mean_n * L["steps"] / secs if secs > 0 else 0.0,
        "list_builds": L["list_builds"], "dangerous_builds": L["dangerous_builds"], "proc_grid": L["proc_grid"],
        "breakdown": L["breakdown"],
        "final_ke": L["thermo"][-1][2] if L["thermo"] and L["thermo"][-1][0] == L["steps"] else None,
        "ke_series": [(st, ke) for st, _, ke in L["thermo"]], "dir": d,
    }


def machine_info(args):
    info = {"nproc": os.cpu_count(), "loadavg_start": os.getloadavg(),
            "env": {k: os.environ[k] for k in ("OMP_WAIT_POLICY", "OMP_PROC_BIND", "OMP_PLACES", "GOMP_SPINCOUNT")
                    if k in os.environ},
            "date": datetime.datetime.now().isoformat(timespec="seconds")}
    try:
        info["kdem_version"] = subprocess.run([args.kdem, "version"], capture_output=True, text=True,
                                              env=dict(os.environ, OMP_NUM_THREADS="1")).stdout.strip()
    except OSError:
        pass
    try:
        out = subprocess.run([args.lmp, "-h"], capture_output=True, text=True).stdout
        m = re.search(r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.*)", out)
        info["lammps_version"] = m.group(1).strip() if m else None
    except OSError:
        pass
    return info


# name: (code, workers, kdem's run.precision)
CONFIGS = {"kdem1": ("kdem", 1, "double"), "kdem2": ("kdem", 2, "double"),
           "kdem1m": ("kdem", 1, "mixed"), "kdem2m": ("kdem", 2, "mixed"),
           "lmp1": ("lammps", 1, None), "lmp2": ("lammps", 2, None)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, default=10000, help="mobile spheres (default 10000)")
    ap.add_argument("--steps", type=int, default=20000, help="drain steps timed per run (default 20000)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per configuration; the fastest is reported")
    ap.add_argument("--work", default=os.path.join(ROOT, "build-bench", "hopper"),
                    help="work dir for the prepared states and runs (default build-bench/hopper)")
    ap.add_argument("--kdem", default=os.path.join(ROOT, "build", "kdem"), help="kdem binary")
    ap.add_argument("--lmp", default="lmp", help="LAMMPS binary")
    ap.add_argument("--mpirun", default="mpirun")
    ap.add_argument("--mpirun-args", default="--allow-run-as-root", help="extra mpirun arguments")
    ap.add_argument("--omp-wait-policy", default="", choices=["", "active", "passive"],
                    help="OMP_WAIT_POLICY of the kdem runs (default: inherited/unset). passive helps "
                         "2-thread runs a lot on a loaded machine, and costs a little on an idle one")
    ap.add_argument("--only", default="kdem1,kdem2,kdem1m,kdem2m,lmp1,lmp2",
                    help="comma list of configurations: kdem1,kdem2 (double), kdem1m,kdem2m (run.precision "
                         "= mixed), lmp1,lmp2")
    ap.add_argument("--json", default=None, help="results file (default WORK/results-N<particles>.json)")
    ap.add_argument("--seed", type=int, default=20240601, help="lattice jitter seed (evaporate seed = seed + 17)")
    ap.add_argument("--opening", type=float, default=14.0, help="outlet width a (default 14)")
    ap.add_argument("--mu-wall", type=float, default=0.3, help="friction of the front/back planes")
    ap.add_argument("--mu-side", type=float, default=0.3, help="friction of the side walls x=0, x=48")
    ap.add_argument("--outlet-y", type=float, default=-5.0, help="remove mobile spheres below this y")
    ap.add_argument("--warmup-steps", type=int, default=40000,
                    help="drain steps run in kdem during preparation (cached) before the timed runs, so "
                         "that they measure a flowing hopper whose outlet removes spheres: the first "
                         "spheres need ~35000 steps to fall from the floor to y=-5 (default 40000; 0 = "
                         "time the drain from the settled pile itself)")
    ap.add_argument("--evaporate-every", type=int, default=100,
                    help="LAMMPS fix evaporate interval N (default 100). fix evaporate forces a neighbour "
                         "list rebuild every N steps, so N=1 makes LAMMPS rebuild at every step")
    ap.add_argument("--lmp-balance", action="store_true", help="add 'balance' before the LAMMPS run")
    ap.add_argument("--thermo-kdem", type=int, default=1000, help="kdem run.thermo_every in the timed runs")
    ap.add_argument("--thermo-lammps", type=int, default=100, help="LAMMPS thermo interval (atom counts)")
    ap.add_argument("--settle-ke", type=float, default=1e-3,
                    help="settled when KE per mobile sphere (units m g d) < this, or when it levels off "
                         "below 10x this (default 1e-3)")
    ap.add_argument("--settle-chunk", type=int, default=20000, help="settling steps per kdem run")
    ap.add_argument("--settle-min-chunks", type=int, default=2)
    ap.add_argument("--settle-max", type=int, default=400000, help="give up settling after this many steps")
    ap.add_argument("--prep-threads", type=int, default=2, help="OMP_NUM_THREADS for the preparation runs")
    ap.add_argument("--force-prepare", action="store_true", help="redo the preparation even if cached")
    ap.add_argument("--prepare-only", action="store_true")
    args = ap.parse_args()

    args.work = os.path.abspath(args.work)
    args.kdem = os.path.abspath(args.kdem)
    if not os.path.exists(args.kdem):
        sys.exit("kdem binary %s not found (build it or pass --kdem)" % args.kdem)
    if shutil.which(args.lmp) is None and not os.path.exists(args.lmp):
        sys.exit("LAMMPS binary %s not found (--lmp)" % args.lmp)
    configs = [c.strip() for c in args.only.split(",") if c.strip()]
    for c in configs:
        if c not in CONFIGS:
            sys.exit("--only: unknown configuration %r (known: %s)" % (c, ", ".join(CONFIGS)))
    os.makedirs(args.work, exist_ok=True)
    if args.omp_wait_policy:
        KDEM_ENV["OMP_WAIT_POLICY"] = args.omp_wait_policy
    p = scene_params(args)
    info = machine_info(args)
    log("machine: %s cores, load average %.2f %.2f %.2f" % ((info["nproc"],) + tuple(info["loadavg_start"])))

    start, meta = prepare(args, p)
    if args.prepare_only:
        return
    _, atoms0, _ = read_data(start)
    n0 = len(atoms0)

    if args.evaporate_every < 10 and any(c.startswith("lmp") for c in configs):
        log("NOTE: fix evaporate every %d steps forces LAMMPS to rebuild its neighbour list every %d "
            "step(s); that, not the pair computation, then dominates the LAMMPS time"
            % (args.evaporate_every, args.evaporate_every))
    results = []
    for rep in range(args.repeat):
        for c in configs:
            code, k, precision = CONFIGS[c]
            log("run %d/%d: %s %d %s..." % (rep + 1, args.repeat, code, k, precision + " " if precision else ""))
            if code == "kdem":
                r = bench_kdem(args, p, start, k, rep, n0, precision)
            else:
                r = bench_lammps(args, p, start, k, rep, n0)
            r["config"] = c
            log("  %.2f s, %.4g particle-steps/s, removed %d, list builds %s"
                % (r["seconds"], r["particle_steps_per_second"], r["removed"], r["list_builds"]))
            results.append(r)

    best = {}
    for c in configs:
        rs = [r for r in results if r["config"] == c]
        b = min(rs, key=lambda r: r["seconds"])
        b = dict(b, seconds_all=[r["seconds"] for r in rs],
                 seconds_median=statistics.median(r["seconds"] for r in rs))
        best[c] = b

    print()
    print("Draining hopper, %d mobile + %d base spheres at start, %d steps (dt %g), best of %d; "
          "machine load average at start %.2f (%d cores)"
          % (meta["mobile"], meta["base"], args.steps, p["dt"], args.repeat, info["loadavg_start"][0], info["nproc"]))
    hdr = "%-11s %-10s %7s %10s %9s %14s %8s %8s %12s" % (
        "code", "parallel", "steps", "mean N", "seconds", "particle-st/s", "removed", "builds", "final KE")
    print(hdr)
    print("-" * len(hdr))
    for c in configs:
        b = best[c]
        ke = "%.5g" % b["final_ke"] if b.get("final_ke") is not None else "-"
        print("%-11s %-10s %7d %10.1f %9.3f %14.4g %8d %8s %12s" % (
            b["code"], b["parallel"], b["steps"], b["mean_particles"], b["seconds"],
            b["particle_steps_per_second"], b["removed"], b["list_builds"], ke))
    ratios = {}
    for num, den, name in (("kdem2", "lmp2", "kdem(2 threads)/LAMMPS(2 ranks)"),
                           ("kdem1", "lmp1", "kdem(1 thread)/LAMMPS(1 rank)"),
                           ("kdem2m", "lmp2", "kdem mixed(2 threads)/LAMMPS(2 ranks)"),
                           ("kdem1m", "lmp1", "kdem mixed(1 thread)/LAMMPS(1 rank)"),
                           ("kdem2m", "kdem2", "kdem mixed/double (2 threads)"),
                           ("kdem1m", "kdem1", "kdem mixed/double (1 thread)"),
                           ("kdem2", "kdem1", "kdem 2 threads / 1 thread"),
                           ("lmp2", "lmp1", "LAMMPS 2 ranks / 1 rank")):
        if num in best and den in best:
            ratios[name] = best[num]["particle_steps_per_second"] / best[den]["particle_steps_per_second"]
    print()
    for name, v in ratios.items():
        print("ratio %-40s %.3f" % (name, v))
    for c in configs:
        bd = best[c].get("breakdown")
        if bd:
            print("LAMMPS %-8s time breakdown (%%): %s" % (best[c]["parallel"],
                  ", ".join("%s %.1f" % (k, v["pct"]) for k, v in bd.items())))

    # sanity: same physics -> similar removals and kinetic energy
    print()
    removed = {c: best[c]["removed"] for c in configs}
    print("sanity: particles removed through the outlet: " + ", ".join("%s %d" % (c, v) for c, v in removed.items()))
    vals = list(removed.values())
    sanity = {"removed": removed}
    if vals:
        spread = max(vals) - min(vals)
        ok = spread <= max(5, 0.2 * max(vals))
        sanity["removed_ok"] = ok
        if max(vals) == 0:
            print("  (no sphere reached y < %g in %d steps: free fall from the floor takes ~%d steps; use "
                  "--steps or --warmup-steps to exercise the outlet)" % (
                      p["outlet_y"], args.steps, int(math.sqrt(2 * (p["floor_y"] + 0.5 - p["outlet_y"]) / p["g"]) / p["dt"])))
        elif not ok:
            print("  WARNING: removal counts differ by %d (more than 20%%)" % spread)
    kes = {c: best[c]["final_ke"] for c in configs if best[c].get("final_ke") is not None}
    if kes:
        print("sanity: kinetic energy of the mobile spheres at the last step: "
              + ", ".join("%s %.5g" % (c, v) for c, v in kes.items()))
        lo, hi = min(kes.values()), max(kes.values())
        sanity["final_ke"] = kes
        sanity["final_ke_spread"] = (hi - lo) / hi if hi > 0 else 0.0
        if hi > 0 and (hi - lo) / hi > 0.25:
            print("  WARNING: final kinetic energies differ by %.0f%%" % (100 * (hi - lo) / hi))

    info["loadavg_end"] = os.getloadavg()
    out = {
        "benchmark": "hopper_drain",
        "args": vars(args),
        "scene": p,
        "prepare": meta,
        "start_data": start,
        "machine": info,
        "kdem_env": dict(KDEM_ENV),
        "runs": [{k: v for k, v in r.items() if k != "ke_series"} for r in results],
        "ke_series": {"%s-r%d" % (r["config"], r["repeat"]): r["ke_series"] for r in results},
        "best": {c: {k: v for k, v in b.items() if k != "ke_series"} for c, b in best.items()},
        "ratios": ratios,
        "sanity": sanity,
    }
    path = args.json or os.path.join(args.work, "results-N%d.json" % args.particles)
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
    print("\nresults written to %s" % path)


if __name__ == "__main__":
    main()
