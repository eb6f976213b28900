#!/usr/bin/python3
"""Hopper flow rate, kdem vs LAMMPS, on identical parameters and identical fills.

For each wall friction mu_W (front/back planes) and each seed:
  1. kdem runs the hopper protocol (`kdem run SCENE.toml --set ...`: fill, settle
     on the temporary plane y = 0.5 for a fixed time T, drain, W from the N(t) fit)
     and writes the filled hopper as D/initial.data;
  2. LAMMPS reads that same D/initial.data, settles it for T with
     `fix wall/gran ... yplane 0.5 NULL`, removes the plane and drains it through
     `fix evaporate` below y = -outlet_drop, printing the mobile count every
     sample_every steps;
  3. both N(t) series are fitted the same way (numpy least squares over the samples
     with N/N0 in [steady_to, steady_from]); W = -slope.
Per mu_W: mean and standard error over the seeds for each code, their difference,
its combined error, and a verdict. Prints a table and writes a JSON file.

Needs Python 3 with numpy (Debian's /usr/bin/python3 has it), kdem and `lmp`.
Reads kdem's run.h5 with h5py if importable, else with `h5dump`, else from the
kdem log. See bench/README.md ("hopper_flow_compare.py").
"""

import argparse
import datetime
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
VERSION = 1  # bump when the protocol of either side changes (invalidates cached runs)
LAMMPS_PROTOCOL = 2  # bump when only the LAMMPS side changes (reruns LAMMPS, keeps cached kdem runs)


def log(msg):
    print("[flow_compare] " + msg, flush=True)


# ----------------------------------------------------------------------------
# parameters


def params_of(args):
    """Everything that defines the physics and the measurement (both codes)."""
    return {
        "width": args.width,
        "height": args.height,
        "depth": 1.2,
        "opening": args.opening,
        "fill": args.fill,
        "mu_side": args.mu_side,
        "kn": 2.0e5,
        "kt": 2.0 / 7.0 * 2.0e5,  # LAMMPS NULL
        "gamma_n": 50.0,
        "gamma_t": 0.0,
        "mu": 0.86,
        "dt": 1.0e-4,
        "skin": 0.2,
        "g": 1.0,
        "floor_y": 0.5,  # the temporary plane: top of the base (y = r)
        "settle_time": args.settle_time,
        "outlet_drop": 1.0,
        "sample_every": args.sample_every,
        "clog_time": args.clog_time,
        "stop_fraction": args.stop_fraction,
        "drain_max_time": args.drain_max_time,
        "steady_from": 0.85,
        "steady_to": 0.25,
        "evaporate_every": args.evaporate_every,
    }


def settle_steps(p):
    return int(round(p["settle_time"] / p["dt"]))


def run_key(p, mu_wall, seed):
    key = dict(p, mu_wall=mu_wall, seed=seed, version=VERSION)
    return key, hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:10]


# ----------------------------------------------------------------------------
# analysis (the same for both codes)


def fit_flow(t, n, n0, steady_from, steady_to):
    """kdem's rule (src/analysis/analysis.cpp): ordinary least squares through the samples
    with steady_to <= N/N0 <= steady_from; W = -slope and the OLS standard error of
    the slope."""
    t = np.asarray(t, float)
    n = np.asarray(n, float)
    frac = n / n0 if n0 > 0 else np.zeros_like(n)
    sel = (frac <= steady_from) & (frac >= steady_to)
    ts, ns = t[sel], n[sel]
    out = {"points": int(sel.sum()), "W": float("nan"), "W_err": float("nan"), "window": [None, None]}
    if len(ts) < 2:
        return out
    a = np.vstack([np.ones_like(ts), ts - ts.mean()]).T
    coef, _, _, _ = np.linalg.lstsq(a, ns, rcond=None)
    out["W"] = float(-coef[1])
    out["window"] = [float(ts[0]), float(ts[-1])]
    if len(ts) > 2:
        rss = float(np.sum((a @ coef - ns) ** 2))
        sxx = float(np.sum((ts - ts.mean()) ** 2))
        out["W_err"] = math.sqrt(rss / (len(ts) - 2) / sxx) if sxx > 0 else 0.0
    return out


def crossing_time(t, n, level):
    """First time N(t) reaches `level` (linear interpolation between samples)."""
    for i in range(1, len(n)):
        if n[i] <= level < n[i - 1] or n[i] == level:
            if n[i] == n[i - 1]:
                return float(t[i])
            return float(t[i - 1] + (t[i] - t[i - 1]) * (n[i - 1] - level) / (n[i - 1] - n[i]))
    return None


def analyse_series(t, n, n0, p):
    fit = fit_flow(t, n, n0, p["steady_from"], p["steady_to"])
    return {
        "fit": fit,
        "t50": crossing_time(t, n, 0.5 * n0),
        "samples": len(t),
        "drain_time": float(t[-1]) if len(t) else 0.0,
        "particles_left": int(n[-1]) if len(n) else None,
    }


def read_dump_frame(path, step):
    """Mobile spheres (type 1) of the frame at `step` of a LAMMPS text dump with
    columns id type x y z vx vy vz omegax omegay omegaz (any order)."""
    with open(path) as f:
        lines = f.read().split("\n")
    i = 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            ts = int(lines[i + 1])
            natoms = int(lines[i + 3])
            j = i + 4
            while not lines[j].startswith("ITEM: ATOMS"):
                j += 1
            cols = lines[j].split()[2:]
            if ts == step:
                rows = [lines[j + 1 + k].split() for k in range(natoms)]
                a = np.array(rows, float).reshape(natoms, len(cols))
                c = {name: a[:, k] for k, name in enumerate(cols)}
                keep = c["type"] == 1
                return {name: v[keep] for name, v in c.items()}
            i = j + 1 + natoms
        else:
            i += 1
    raise RuntimeError("no frame at step %d in %s" % (step, path))


def pile_state(frame):
    """The drain-start state: count, kinetic energy per sphere (translational plus
    rotational, m = 1, I = 0.1 m d^2 for d = 1), centre-of-mass height, mean height
    of the 10 highest spheres."""
    n = len(frame["y"])
    if n == 0:
        return {"N": 0}
    v2 = frame["vx"] ** 2 + frame["vy"] ** 2 + frame["vz"] ** 2
    w2 = frame["omegax"] ** 2 + frame["omegay"] ** 2 + frame["omegaz"] ** 2
    ke = 0.5 * float(np.sum(v2)) + 0.5 * 0.1 * float(np.sum(w2))
    ys = np.sort(frame["y"])
    return {"N": n, "ke_per_sphere": ke / n, "y_cm": float(np.mean(ys)), "y_top10": float(np.mean(ys[-10:])),
            "y_min": float(ys[0])}


# ----------------------------------------------------------------------------
# kdem


def kdem_scene_text(p):
    """The [hopper] scene (everything explicit; the varied parameters are also
    given again with --set on the command line)."""
    return "\n".join([
        "# generated by bench/hopper_flow_compare.py",
        "[run]",
        "dt = %r" % p["dt"],
        "seed = 1",
        "thermo_every = %d" % p["sample_every"],  # N in the log at every sample (fallback reader)
        "[hopper]",
        "width = %r" % p["width"],
        "height = %r" % p["height"],
        "depth = %r" % p["depth"],
        "opening = %r" % p["opening"],
        "fill = %d" % p["fill"],
        "mu_wall = 0.3",
        "mu_side = %r" % p["mu_side"],
        "settle_ke = 1e-30",
        "settle_max_time = %r" % p["settle_time"],
        "settle_check_every = %d" % p["sample_every"],
        "outlet_drop = %r" % p["outlet_drop"],
        "clog_time = %r" % p["clog_time"],
        "drain_max_time = %r" % p["drain_max_time"],
        "sample_every = %d" % p["sample_every"],
        "packing_every = 10000",
        "field_every = 100",
        "field_cell = 1.0",
        "field_height = %r" % min(20.0, p["height"]),
        "steady_from = %r" % p["steady_from"],
        "steady_to = %r" % p["steady_to"],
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
        "[output]",
        'dir = "out"',
    ]) + "\n"


def kdem_command(args, p, scene, mu_wall, seed, outdir):
    s = settle_steps(p)
    cmd = [args.kdem, "run", scene,
           "--set", "hopper.width=%r" % p["width"],
           "--set", "hopper.opening=%r" % p["opening"],
           "--set", "hopper.mu_wall=%r" % mu_wall,
           "--set", "run.seed=%d" % seed,
           "--set", "output.dir=%s" % outdir,
           "--set", "hopper.height=%r" % p["height"],
           "--set", "hopper.fill=%d" % p["fill"],
           "--set", "hopper.settle_ke=1e-30",
           "--set", "hopper.settle_max_time=%r" % p["settle_time"],
           # the state at the drain start (frame at step = settle steps), for the comparison
           "--set", "output.dump=drain_start.dump",
           "--set", "output.dump_every=%d" % s]
    if p["stop_fraction"] > 0:
        cmd += ["--set", "hopper.drain_stop_fraction=%r" % p["stop_fraction"]]
    return cmd


def read_h5_series(path):
    """(t, N) of run.h5 /timeseries: h5py, else h5dump; None if neither works."""
    try:
        import h5py  # noqa: F401  (optional)
        with h5py.File(path, "r") as f:
            return np.array(f["/timeseries/t"]), np.array(f["/timeseries/N"])
    except ImportError:
        pass
    if shutil.which("h5dump") is None:
        return None
    out = []
    for name in ("/timeseries/t", "/timeseries/N"):
        r = subprocess.run(["h5dump", "-d", name, "-y", "-w", "0", path], capture_output=True, text=True)
        if r.returncode != 0:
            return None
        m = re.search(r"DATA\s*\{(.*?)\}", r.stdout, re.S)
        if not m:
            return None
        out.append(np.array([float(v) for v in m.group(1).replace(",", " ").split()]))
    return out[0], out[1]


KDEM_DRAIN = re.compile(r"^\[drain\] step (\d+) t=\S+ N=(\d+) ", re.M)


def series_from_kdem_log(text, p):
    s = settle_steps(p)
    pts = {}
    for m in KDEM_DRAIN.finditer(text):
        step, n = int(m.group(1)), int(m.group(2))
        if step >= s and (step - s) % p["sample_every"] == 0:
            pts[step] = n
    steps = sorted(pts)
    return np.array([(k - s) * p["dt"] for k in steps]), np.array([pts[k] for k in steps], float)


def run_kdem(args, p, scene, mu_wall, seed, d):
    outdir = os.path.join(d, "out")
    os.makedirs(outdir, exist_ok=True)
    cmd = kdem_command(args, p, scene, mu_wall, seed, outdir)
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(args.kdem_threads)
    env.setdefault("OMP_PROC_BIND", "false")
    if args.omp_wait_policy:
        env["OMP_WAIT_POLICY"] = args.omp_wait_policy
    logp = os.path.join(d, "kdem.log")
    with open(logp, "w") as f:
        f.write("# " + " ".join(cmd) + "\n")
        f.flush()
        t0 = time.perf_counter()
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, cwd=d)
        wall = time.perf_counter() - t0
    text = open(logp).read()
    if r.returncode != 0:
        raise RuntimeError("kdem failed (rc %d), see %s:\n%s" % (r.returncode, logp, text[-2000:]))
    summ = json.load(open(os.path.join(outdir, "summary.json")))
    if abs(summ["settle_time"] - settle_steps(p) * p["dt"]) > 0.5 * p["dt"]:
        raise RuntimeError("kdem settled %r tau, not %r (%s)" % (summ["settle_time"], settle_steps(p) * p["dt"], logp))
    ser = read_h5_series(os.path.join(outdir, "run.h5"))
    source = "run.h5"
    if ser is None:
        ser, source = series_from_kdem_log(text, p), "kdem.log"
    t, n = ser
    n0 = int(summ["particles_initial"])
    res = analyse_series(t, n, n0, p)
    fill = re.search(r"\[fill\] (\d+) spheres inserted, (\d+) kept", text)
    state = pile_state(read_dump_frame(os.path.join(outdir, "drain_start.dump"), settle_steps(p)))
    res.update({
        "code": "kdem",
        "command": cmd,
        "N0": n0,
        "kept": int(fill.group(2)) if fill else None,
        "series_source": source,
        "t": [float(x) for x in t],
        "N": [float(x) for x in n],
        "summary_flow_rate": summ.get("flow_rate"),
        "summary_flow_rate_err": summ.get("flow_rate_err"),
        "end_reason": summ.get("end_reason"),
        "settle_time": summ.get("settle_time"),
        "settle_ke_per_particle": summ.get("settle_ke_per_particle"),
        "drain_start": state,
        "wall_s": wall,
        "particle_steps_per_second": summ.get("particle_steps_per_second"),
        "data": os.path.join(outdir, "initial.data"),
    })
    return res


# ----------------------------------------------------------------------------
# LAMMPS


def lammps_input(p, data, mu_wall, seed, skin=None, traj_every=0, settle_only=False, extra=""):
    """The LAMMPS input. The trajectory check uses `traj_every` (a full-precision dump
    of the mobile spheres), `settle_only` (stop after the settle), `skin` and `extra`
    (commands that change only the summation order, for the round-off control run)."""
    kn = p["kn"]
    wall = "%r NULL %r %r %%r 0" % (kn, p["gamma_n"], p["gamma_t"])
    s = settle_steps(p)
    chunk = p["sample_every"]
    n_chunks = int(math.ceil(p["drain_max_time"] / p["dt"] / chunk))
    clog_chunks = int(math.ceil(p["clog_time"] / p["dt"] / chunk))
    lines = [
        "# generated by bench/hopper_flow_compare.py (mu_W = %r, seed %d)" % (mu_wall, seed),
        "units lj",
        "atom_style sphere",
        "boundary f f f",
        "newton off",
        "comm_modify vel yes",
        "read_data %s" % data,
        "group mobile type 1",
        "group base type 2",
        "neighbor %r bin" % (p["skin"] if skin is None else skin),
        "neigh_modify delay 0 every 1 check yes exclude group base base",
        extra,
        "pair_style gran/hertz/history %r NULL %r %r %r 0" % (kn, p["gamma_n"], p["gamma_t"], p["mu"]),
        "pair_coeff * *",
        "timestep %r" % p["dt"],
        "fix freeze base freeze",
        "fix integ mobile nve/sphere",
        "fix grav mobile gravity %r vector 0 -1 0" % p["g"],
        "fix wz mobile wall/gran hertz/history %s zplane 0.0 %r" % (wall % mu_wall, p["depth"]),
        "fix wx mobile wall/gran hertz/history %s xplane 0.0 %r" % (wall % p["mu_side"], p["width"]),
        "fix wy mobile wall/gran hertz/history %s yplane %r NULL" % (wall % p["mu"], p["floor_y"]),
        "variable nm equal count(mobile)",
        "compute ket mobile ke",
        "compute rot mobile erotate/sphere",
        "thermo_style custom step v_nm c_ket c_rot",
        "thermo_modify lost ignore norm no flush yes",
        "thermo %d" % chunk,
        "# settle for a fixed time on the temporary plane",
    ]
    if traj_every:
        lines += ["dump traj mobile custom %d traj.dump id type x y z vx vy vz omegax omegay omegaz" % traj_every,
                  "dump_modify traj sort id format float %.17g"]
    lines.append("run %d" % s)
    if settle_only:
        return "\n".join(lines) + "\n"
    lines += [
        "unfix wy",
        "write_dump mobile custom drain_start.dump id type x y z vx vy vz omegax omegay omegaz modify sort id",
        "# drain: N(t) every %d steps; stop when empty, N/N0 < %r, no removal for %r tau, or after %r tau"
        % (chunk, p["stop_fraction"], p["clog_time"], p["drain_max_time"]),
        "region out block INF INF INF %r INF INF units box" % (-p["outlet_drop"]),
        "fix evap mobile evaporate %d 100000 out %d" % (p["evaporate_every"], 1000 + seed),
        "variable n0 equal ${nm}",
        "variable nstop equal %r*${n0}" % p["stop_fraction"],
        "variable prevn equal ${n0}",
        "variable idle equal 0",
        "variable k loop %d" % n_chunks,
        # The first chunk sets up the changed fixes; the others continue with 'pre no':
        # a set-up would recompute the forces with the full-step velocities (and
        # rescale sliding contacts' history to that Coulomb limit), which perturbs the
        # trajectory at every chunk (~1e-7 in x), unlike one continuous run.
        "variable pre string yes",
        "label drain",
        "run %d pre ${pre} post no" % chunk,
        "variable pre string no",
        "variable nnow equal ${nm}",
        'if "${nnow} == 0" then "jump SELF drained"',
        'if "${nnow} < ${nstop}" then "jump SELF drained"',
        'if "${nnow} < ${prevn}" then "variable idle equal 0" else "variable idle equal $(v_idle+1)"',
        'if "${idle} >= %d" then "jump SELF drained"' % clog_chunks,
        "variable prevn equal ${nnow}",
        "next k",
        "jump SELF drain",
        "label drained",
        'print "DRAIN_END step $(step) mobile ${nm} evaporated $(f_evap)"',
    ]
    return "\n".join(lines) + "\n"


THERMO = re.compile(r"^\s*(\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s*$", re.M)


def run_lammps(args, p, data, mu_wall, seed, d):
    os.makedirs(d, exist_ok=True)
    inp = os.path.join(d, "in.flow")
    with open(inp, "w") as f:
        f.write(lammps_input(p, data, mu_wall, seed))
    logp = os.path.join(d, "log.lammps")
    cmd = [args.lmp, "-in", inp, "-log", logp, "-screen", "none"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    text = open(logp).read() if os.path.exists(logp) else ""
    if r.returncode != 0 or "DRAIN_END" not in text:
        raise RuntimeError("LAMMPS failed (rc %d), see %s:\n%s%s" % (r.returncode, logp, text[-2000:], r.stderr[-1000:]))
    s = settle_steps(p)
    rows = {}
    for m in THERMO.finditer(text):
        try:
            rows[int(m.group(1))] = (float(m.group(2)), float(m.group(3)), float(m.group(4)))
        except ValueError:
            continue
    drain = sorted(k for k in rows if k >= s and (k - s) % p["sample_every"] == 0)
    t = np.array([(k - s) * p["dt"] for k in drain])
    n = np.array([rows[k][0] for k in drain])
    n0 = int(n[0])
    res = analyse_series(t, n, n0, p)
    end = re.search(r"DRAIN_END step (\d+)\S* mobile (\d+)\S* evaporated (\d+)", text)
    nleft = int(end.group(2))
    steps_total = int(end.group(1))
    evaporated = int(end.group(3))
    if n0 - nleft != evaporated:  # thermo_modify lost ignore would hide atoms lost otherwise
        log("WARNING: LAMMPS lost atoms other than through the outlet: N0 %d, left %d, evaporated %d (%s)"
            % (n0, nleft, evaporated, logp))
    if nleft == 0:
        reason = "empty"
    elif nleft < p["stop_fraction"] * n0:
        reason = "stop_fraction"
    elif steps_total - s >= int(math.ceil(p["drain_max_time"] / p["dt"] / p["sample_every"])) * p["sample_every"]:
        reason = "drain_max_time"
    else:
        reason = "no_removal"  # kdem: clogged or stalled
    loop = [float(x) for x in re.findall(r"Loop time of (\S+) on", text)]
    natoms = sum(rows[k][0] for k in rows)  # rough particle-step count (mobile only, per sample)
    ke = rows.get(s)
    state = pile_state(read_dump_frame(os.path.join(d, "drain_start.dump"), s))
    res.update({
        "code": "lammps",
        "protocol": LAMMPS_PROTOCOL,
        "command": cmd,
        "N0": n0,
        "t": [float(x) for x in t],
        "N": [float(x) for x in n],
        "end_reason": reason,
        "evaporated": evaporated,
        "settle_ke_per_particle": (ke[1] + ke[2]) / ke[0] if ke and ke[0] > 0 else None,
        "drain_start": state,
        "wall_s": wall,
        "loop_s": sum(loop),
        "mobile_steps_per_second_approx": natoms * p["sample_every"] / sum(loop) if loop and sum(loop) > 0 else None,
    })
    return res


# ----------------------------------------------------------------------------
# one (mu_W, seed): kdem then LAMMPS on kdem's initial.data, cached


def one_case(args, p, scene, mu_wall, seed):
    key, digest = run_key(p, mu_wall, seed)
    d = os.path.join(args.work, "muW%g-seed%d-%s" % (mu_wall, seed, digest))
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "key.json"), "w") as f:
        json.dump(key, f, indent=1, sort_keys=True)
    out = {}
    for code in ("kdem", "lammps"):
        path = os.path.join(d, code + ".json")
        if os.path.exists(path) and not args.force and not (code == "lammps" and out.get("kdem_rerun")):
            cached = json.load(open(path))
            if code == "kdem" or cached.get("protocol") == LAMMPS_PROTOCOL:
                out[code] = cached
                log("mu_W %g seed %d %s: cached (%s)" % (mu_wall, seed, code, path))
                continue
        log("mu_W %g seed %d %s: running in %s ..." % (mu_wall, seed, code, os.path.join(d, code)))
        if code == "kdem":
            r = run_kdem(args, p, scene, mu_wall, seed, os.path.join(d, "kdem"))
            out["kdem_rerun"] = True
        else:
            r = run_lammps(args, p, out["kdem"]["data"], mu_wall, seed, os.path.join(d, "lammps"))
        with open(path, "w") as f:
            json.dump(r, f)
        out[code] = r
        f = r["fit"]
        log("  %s: N0 %d, W = %.4g +- %.2g (%d points, t in [%.1f, %.1f]), end %s, %.0f s"
            % (code, r["N0"], f["W"], f["W_err"], f["points"], f["window"][0] or 0, f["window"][1] or 0,
               r["end_reason"], r["wall_s"]))
    out.pop("kdem_rerun", None)
    k = out["kdem"]
    if k.get("summary_flow_rate") is not None and np.isfinite(k["fit"]["W"]):
        dev = abs(k["fit"]["W"] - k["summary_flow_rate"])
        if dev > 1e-6 * max(1.0, abs(k["summary_flow_rate"])):
            log("WARNING: numpy refit of kdem's N(t) (%.6g) differs from summary.json flow_rate (%.6g)"
                % (k["fit"]["W"], k["summary_flow_rate"]))
    if out["lammps"]["N0"] != k["N0"]:
        log("WARNING: N0 differs: kdem %d, LAMMPS %d" % (k["N0"], out["lammps"]["N0"]))
    return out


# ----------------------------------------------------------------------------
# trajectory check: same fill, same law -> the codes separate only by round-off


def read_dump_frames(path):
    """{step: {id: (x, y, z)}} of the mobile spheres of every frame of a text dump."""
    out = {}
    for fr in open(path).read().split("ITEM: TIMESTEP\n")[1:]:
        lines = fr.split("\n")
        step, n = int(lines[0]), int(lines[2])
        cols = lines[7].split()[2:]
        a = np.array([ln.split() for ln in lines[8:8 + n]], float).reshape(n, len(cols))
        ci = {k: j for j, k in enumerate(cols)}
        m = a[:, ci["type"]] == 1
        out[step] = {int(i): a[k, [ci["x"], ci["y"], ci["z"]]] for k, i in zip(np.nonzero(m)[0], a[m, ci["id"]])}
    return out


def max_dx(fa, fb):
    ids = sorted(set(fa) & set(fb))
    if not ids:
        return float("nan")
    return float(np.max(np.abs(np.array([fa[i] for i in ids]) - np.array([fb[i] for i in ids]))))


def trajectory_check(args, p, scene, mu_wall, seed, steps, every=500):
    """Settles seed's fill for `steps` steps in kdem and twice in LAMMPS (the second
    with skin 0.3 and no atom sorting: other summation orders, the same physics) and
    compares the positions frame by frame. With the same contact law, walls and
    integrator, kdem - LAMMPS grows from round-off at the same (Lyapunov) rate as
    LAMMPS - LAMMPS'; a difference in the law would show at once as O(dt^2 dF/m)."""
    q = dict(p, settle_time=steps * p["dt"])
    d = os.path.join(args.work, "trajcheck-muW%g-seed%d-%d" % (mu_wall, seed, steps))
    os.makedirs(d, exist_ok=True)
    kd = os.path.join(d, "kdem")
    cmd = [args.kdem, "run", scene, "--set", "hopper.mu_wall=%r" % mu_wall, "--set", "run.seed=%d" % seed,
           "--set", "hopper.width=%r" % p["width"], "--set", "hopper.opening=%r" % p["opening"],
           "--set", "hopper.height=%r" % p["height"], "--set", "hopper.fill=%d" % p["fill"],
           "--set", "hopper.settle_ke=1e-30", "--set", "hopper.settle_max_time=%r" % q["settle_time"],
           "--set", "hopper.drain_max_time=%r" % p["dt"], "--set", "output.dir=%s" % kd,
           "--set", "output.dump=traj.dump", "--set", "output.dump_every=%d" % every]
    env = dict(os.environ, OMP_NUM_THREADS=str(args.kdem_threads))
    if args.omp_wait_policy:
        env["OMP_WAIT_POLICY"] = args.omp_wait_policy
    os.makedirs(kd, exist_ok=True)
    with open(os.path.join(d, "kdem.log"), "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, cwd=d)
    if r.returncode != 0:
        raise RuntimeError("kdem failed in the trajectory check, see %s" % os.path.join(d, "kdem.log"))
    data = os.path.join(kd, "initial.data")
    for name, skin, extra in (("lammps", None, ""), ("lammps2", 0.3, "atom_modify sort 0 0.0")):
        ld = os.path.join(d, name)
        os.makedirs(ld, exist_ok=True)
        with open(os.path.join(ld, "in.traj"), "w") as f:
            f.write(lammps_input(q, data, mu_wall, seed, skin=skin, traj_every=every, settle_only=True, extra=extra))
        r = subprocess.run([args.lmp, "-in", "in.traj", "-log", "log.lammps", "-screen", "none"], cwd=ld,
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError("LAMMPS failed in the trajectory check, see %s" % os.path.join(ld, "log.lammps"))
    fk = read_dump_frames(os.path.join(kd, "traj.dump"))
    f1 = read_dump_frames(os.path.join(d, "lammps", "traj.dump"))
    f2 = read_dump_frames(os.path.join(d, "lammps2", "traj.dump"))
    rows = [(st, max_dx(fk[st], f1[st]), max_dx(f2[st], f1[st])) for st in sorted(f1) if st in fk and st in f2]

    def first_above(col, level):
        return next((row[0] for row in rows if row[col] > level), None)

    res = {"mu_wall": mu_wall, "seed": seed, "steps": steps, "dir": d, "rows": rows,
           "kdem_lammps_first_above_1e-9": first_above(1, 1e-9),
           "lammps_lammps2_first_above_1e-9": first_above(2, 1e-9),
           "kdem_lammps_first_above_1e-3": first_above(1, 1e-3),
           "lammps_lammps2_first_above_1e-3": first_above(2, 1e-3)}
    print()
    print("Trajectory check, mu_W %g, seed %d: max |x_a - x_b| over the mobile spheres while settling (%s)"
          % (mu_wall, seed, d))
    print("  %7s  %14s  %17s" % ("step", "kdem - LAMMPS", "LAMMPS' - LAMMPS"))
    for st, a, b in rows:
        if st % (10 * every) == 0 or st == rows[-1][0]:
            print("  %7d  %14.3e  %17.3e" % (st, a, b))
    print("  first step above 1e-9: kdem-LAMMPS %s, LAMMPS'-LAMMPS %s; above 1e-3: %s, %s"
          % (res["kdem_lammps_first_above_1e-9"], res["lammps_lammps2_first_above_1e-9"],
             res["kdem_lammps_first_above_1e-3"], res["lammps_lammps2_first_above_1e-3"]))
    return res


# ----------------------------------------------------------------------------
# statistics


def mean_sem(values, fit_errs):
    v = np.array([x for x in values if np.isfinite(x)])
    n = len(v)
    if n == 0:
        return {"n": 0, "mean": float("nan"), "std": float("nan"), "sem": float("nan"), "sem_source": None}
    if n == 1:
        e = [x for x in fit_errs if np.isfinite(x)]
        return {"n": 1, "mean": float(v[0]), "std": float("nan"), "sem": float(e[0]) if e else float("nan"),
                "sem_source": "fit (one seed: OLS error only, an underestimate)"}
    std = float(np.std(v, ddof=1))
    return {"n": n, "mean": float(np.mean(v)), "std": std, "sem": std / math.sqrt(n), "sem_source": "seeds"}


def verdict(z, agree, marginal):
    if not np.isfinite(z):
        return "n/a"
    if abs(z) < agree:
        return "agree"
    if abs(z) < marginal:
        return "marginal"
    return "DISAGREE"


def compare(cases, mu_wall, args):
    wk = [c["kdem"]["fit"]["W"] for c in cases]
    wl = [c["lammps"]["fit"]["W"] for c in cases]
    sk = mean_sem(wk, [c["kdem"]["fit"]["W_err"] for c in cases])
    sl = mean_sem(wl, [c["lammps"]["fit"]["W_err"] for c in cases])
    diff = sk["mean"] - sl["mean"]
    sig = math.sqrt(sk["sem"] ** 2 + sl["sem"] ** 2)
    z = diff / sig if sig > 0 else float("nan")
    paired = [a - b for a, b in zip(wk, wl)]
    sp = mean_sem(paired, [math.hypot(c["kdem"]["fit"]["W_err"], c["lammps"]["fit"]["W_err"]) for c in cases])

    def state_means(code, name):
        v = [c[code]["drain_start"].get(name) for c in cases]
        v = [x for x in v if x is not None]
        return float(np.mean(v)) if v else None

    return {
        "mu_wall": mu_wall,
        "seeds": [c["seed"] for c in cases],
        "W_kdem": wk,
        "W_lammps": wl,
        "kdem": sk,
        "lammps": sl,
        "diff": diff,
        "diff_sigma": sig,
        "z": z,
        "rel_diff": diff / sl["mean"] if sl["mean"] else float("nan"),
        "verdict": verdict(z, args.agree_sigma, args.marginal_sigma),
        "paired": sp,
        "t50_kdem": [c["kdem"]["t50"] for c in cases],
        "t50_lammps": [c["lammps"]["t50"] for c in cases],
        "drain_start_mean": {code: {name: state_means(code, name) for name in ("ke_per_sphere", "y_cm", "y_top10")}
                             for code in ("kdem", "lammps")},
    }


def print_tables(p, results, comps):
    print()
    print("Hopper flow rate W (spheres/tau), kdem vs LAMMPS: width %g, opening %g, height %g, fill %d, "
          "settle %g tau, window N/N0 in [%g, %g]" % (p["width"], p["opening"], p["height"], p["fill"],
                                                     p["settle_time"], p["steady_to"], p["steady_from"]))
    print()
    hdr = "%-5s %-5s %5s | %-7s %8s %7s %4s %6s %13s | %-7s %8s %7s %4s %6s %13s | %9s %9s"
    print(hdr % ("mu_W", "seed", "N0", "code", "W", "fit_err", "pts", "t50", "end", "code", "W", "fit_err", "pts",
                 "t50", "end", "KE0 k", "KE0 l"))
    for mu in sorted(results):
        for c in results[mu]:
            row = [("%g" % mu), str(c["seed"]), str(c["kdem"]["N0"])]
            for code in ("kdem", "lammps"):
                r = c[code]
                row += [code, "%.4g" % r["fit"]["W"], "%.2g" % r["fit"]["W_err"], str(r["fit"]["points"]),
                        "%.1f" % r["t50"] if r["t50"] is not None else "-", r["end_reason"]]
            row += ["%.2e" % c["kdem"]["drain_start"]["ke_per_sphere"], "%.2e" % c["lammps"]["drain_start"]["ke_per_sphere"]]
            print(hdr % tuple(row))
    print()
    print("Drain-start state (mean over seeds): y_cm = centre-of-mass height, y_top10 = mean of the 10 highest")
    for cmp in comps:
        s = cmp["drain_start_mean"]
        print("  mu_W %-4g  kdem: KE/sphere %.2e  y_cm %.3f  y_top10 %.3f   LAMMPS: KE/sphere %.2e  y_cm %.3f  y_top10 %.3f"
              % (cmp["mu_wall"], s["kdem"]["ke_per_sphere"], s["kdem"]["y_cm"], s["kdem"]["y_top10"],
                 s["lammps"]["ke_per_sphere"], s["lammps"]["y_cm"], s["lammps"]["y_top10"]))
    print()
    h2 = "%-5s %3s | %8s %7s | %8s %7s | %8s %7s %6s %7s | %-9s | %s"
    print(h2 % ("mu_W", "n", "W kdem", "sem", "W LAMMPS", "sem", "diff", "sigma", "z", "rel", "verdict",
                "paired diff (mean +- sem)"))
    for cmp in comps:
        print(h2 % ("%g" % cmp["mu_wall"], cmp["kdem"]["n"], "%.4g" % cmp["kdem"]["mean"], "%.2g" % cmp["kdem"]["sem"],
                    "%.4g" % cmp["lammps"]["mean"], "%.2g" % cmp["lammps"]["sem"], "%+.3g" % cmp["diff"],
                    "%.2g" % cmp["diff_sigma"], "%+.2f" % cmp["z"], "%+.1f%%" % (100 * cmp["rel_diff"]),
                    cmp["verdict"], "%+.3g +- %.2g" % (cmp["paired"]["mean"], cmp["paired"]["sem"])))
    if any(c["kdem"]["n"] == 1 for c in comps):
        print("  (one seed: the errors are the OLS errors of the fits, which underestimate the seed-to-seed spread)")
    print()


# ----------------------------------------------------------------------------


def parse_list(text, conv):
    return [conv(x) for x in text.split(",") if x.strip()]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="3",
                    help="number of seeds N (seeds 1..N) or a comma-separated list, e.g. 4,5 or 7, for seed 7 alone (default 3)")
    ap.add_argument("--mu-wall", default="0.3,0.9", help="front/back wall frictions (default 0.3,0.9)")
    ap.add_argument("--width", type=float, default=24.0)
    ap.add_argument("--opening", type=float, default=8.0)
    ap.add_argument("--height", type=float, default=50.0, help="fill box height (default 50)")
    ap.add_argument("--fill", type=int, default=3000,
                    help="spheres inserted before overlap deletion (default 3000: ~580 kept in 24 x 50)")
    ap.add_argument("--mu-side", type=float, default=0.3)
    ap.add_argument("--settle-time", type=float, default=30.0, help="fixed settling time T in tau (default 30)")
    ap.add_argument("--sample-every", type=int, default=1000, help="N(t) interval in steps (default 1000)")
    ap.add_argument("--clog-time", type=float, default=10.0,
                    help="end the drain after this long without a removal (tau, default 10)")
    ap.add_argument("--stop-fraction", type=float, default=0.15,
                    help="end the drain once N/N0 < this (default 0.15; 0 drains to the end; kdem's "
                         "hopper.drain_stop_fraction)")
    ap.add_argument("--drain-max-time", type=float, default=300.0, help="cap on the drain (tau, default 300)")
    ap.add_argument("--evaporate-every", type=int, default=1, help="LAMMPS fix evaporate interval (default 1)")
    ap.add_argument("--kdem", default=os.path.join(ROOT, "build", "kdem"), help="kdem binary (default build/kdem)")
    ap.add_argument("--kdem-threads", type=int, default=2, help="OMP_NUM_THREADS of the kdem runs (default 2)")
    ap.add_argument("--omp-wait-policy", default="passive", choices=["", "active", "passive"],
                    help="OMP_WAIT_POLICY of the kdem runs (default passive; '' leaves it unset)")
    ap.add_argument("--lmp", default="lmp", help="LAMMPS binary (serial)")
    ap.add_argument("--work", default=os.path.join(ROOT, "build-flow", "work"),
                    help="work dir (default build-flow/work; runs are cached there by their parameters)")
    ap.add_argument("--json", default=None, help="results file (default WORK/flow_compare.json)")
    ap.add_argument("--force", action="store_true", help="rerun even if a cached result exists")
    ap.add_argument("--trajectory-check", type=int, default=0, metavar="STEPS",
                    help="also settle the first seed's fill for STEPS steps in kdem and twice in LAMMPS (other "
                         "summation order) per mu_W and compare the trajectories (e.g. 60000)")
    ap.add_argument("--agree-sigma", type=float, default=2.0, help="|diff| below this many sigma: agree")
    ap.add_argument("--marginal-sigma", type=float, default=3.0, help="below this: marginal; above: DISAGREE")
    args = ap.parse_args()

    seeds = list(range(1, int(args.seeds) + 1)) if args.seeds.strip().isdigit() else parse_list(args.seeds, int)
    mus = parse_list(args.mu_wall, float)
    args.kdem = os.path.abspath(args.kdem)
    args.work = os.path.abspath(args.work)
    if not os.access(args.kdem, os.X_OK):
        sys.exit("kdem binary %s not found (build it, or pass --kdem)" % args.kdem)
    if shutil.which(args.lmp) is None:
        sys.exit("LAMMPS binary %s not found (--lmp)" % args.lmp)
    p = params_of(args)
    if abs(settle_steps(p) * p["dt"] - p["settle_time"]) > 1e-9 or settle_steps(p) % p["sample_every"]:
        sys.exit("--settle-time must be a multiple of sample_every * dt (%g)" % (p["sample_every"] * p["dt"]))
    if math.ceil(p["settle_time"] / p["dt"]) != settle_steps(p):  # kdem settles ceil(T / dt) steps
        sys.exit("--settle-time %r: T / dt rounds up to %d steps in kdem, not %d; pick another T"
                 % (p["settle_time"], math.ceil(p["settle_time"] / p["dt"]), settle_steps(p)))
    os.makedirs(args.work, exist_ok=True)
    scene = os.path.join(args.work, "scene.toml")
    with open(scene, "w") as f:
        f.write(kdem_scene_text(p))
    t_start = time.time()
    load0 = os.getloadavg()
    log("seeds %s, mu_W %s, work %s, kdem %s, %d thread(s)" % (seeds, mus, args.work, args.kdem, args.kdem_threads))

    results = {}
    for mu in mus:
        results[mu] = []
        for seed in seeds:
            c = one_case(args, p, scene, mu, seed)
            c["seed"] = seed
            results[mu].append(c)
    comps = [compare(results[mu], mu, args) for mu in mus]
    print_tables(p, results, comps)
    traj = []
    if args.trajectory_check > 0:
        if args.trajectory_check % 500:
            sys.exit("--trajectory-check must be a multiple of 500 steps")
        for mu in mus:
            traj.append(trajectory_check(args, p, scene, mu, seeds[0], args.trajectory_check))
        print()

    out = {
        "created": datetime.datetime.now().isoformat(timespec="seconds"),
        "argv": sys.argv,
        "args": vars(args),
        "parameters": p,
        "scene": scene,
        "load_average_start": load0,
        "load_average_end": os.getloadavg(),
        "wall_s": time.time() - t_start,
        "comparison": comps,
        "trajectory_check": traj,
        "runs": {("%g" % mu): [{"seed": c["seed"], "kdem": c["kdem"], "lammps": c["lammps"]} for c in results[mu]]
                 for mu in mus},
    }
    path = args.json or os.path.join(args.work, "flow_compare.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    log("wrote %s" % path)
    return 0 if all(c["verdict"] != "DISAGREE" for c in comps) else 1


if __name__ == "__main__":
    sys.exit(main())
