#!/usr/bin/env python3
"""The study's hopper script (examples/lammps/in.hopper) run by Debian's lmp and by
`kdem lammps` over several seeds: N(t) of each drain, its flow rate W (the slope
of N(t) over the steady window, as docs/study.md fits it), and Welch's t-test of
the two codes' mean W.

    python3 bench/lammps_hopper_stats.py KDEM [--seeds 1 2 3 4] [--var NAME VALUE ...]
                                              [--out DIR] [--lmp lmp]

Each run's thermo table goes to DIR/<code>-<seed>.txt (default DIR
lammps-hopper-stats). The steady window is N between 90% and 30% of N at the
start of the drain, as the study's fits take it (fewer points: the whole drain).
The seeds change the random fill, so the piles differ: the test asks whether
the two codes' W come from one distribution (|t| below the 95% two-sided
critical value of Student's t with Welch's degrees of freedom). Exit 0 when they
do, 1 when they differ, 2 on bad input or a failed run.
"""
import argparse
import math
import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "examples", "lammps", "in.hopper")
ROW = re.compile(r"^\s*(\d+)\s+(\d+)\s+(\S+)\s+(\S+)\s*$")

# Student's t two-sided 95% critical values by degrees of freedom (df > 30: 2.0).
T95 = {1: 12.71, 2: 4.30, 3: 3.18, 4: 2.78, 5: 2.57, 6: 2.45, 7: 2.36, 8: 2.31, 9: 2.26, 10: 2.23,
       12: 2.18, 15: 2.13, 20: 2.09, 25: 2.06, 30: 2.04}


def t95(df):
    keys = sorted(k for k in T95 if k <= max(1, math.floor(df)))
    return T95[keys[-1]] if df <= 30 else 2.0


def drain_rows(text):
    """(time, atoms) of the last thermo table: the drain run's."""
    tables, rows = [], None
    for line in text.splitlines():
        if line.startswith("Step Atoms KinEng Time"):
            rows = []
            tables.append(rows)
        elif rows is not None:
            m = ROW.match(line)
            if m:
                rows.append((float(m.group(4)), int(m.group(2))))
    if not tables or len(tables[-1]) < 3:
        raise RuntimeError("no drain table in the output")
    return tables[-1]


def flow_rate(rows):
    n0 = rows[0][1]
    window = [(t, n) for t, n in rows if 0.3 * n0 <= n <= 0.9 * n0]
    if len(window) < 5:
        window = rows
    mt = sum(t for t, _ in window) / len(window)
    mn = sum(n for _, n in window) / len(window)
    sxx = sum((t - mt) ** 2 for t, _ in window)
    sxy = sum((t - mt) * (n - mn) for t, n in window)
    return -sxy / sxx


def run(cmd, out, cwd):
    with open(out, "w") as f:
        done = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=cwd)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {done.returncode}); see {out}")
    return open(out).read()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kdem")
    ap.add_argument("--seeds", type=int, nargs="+", default=[4821, 5171, 6203, 7919])
    ap.add_argument("--var", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    ap.add_argument("--out", default="lammps-hopper-stats")
    ap.add_argument("--lmp", default="lmp")
    a = ap.parse_args()
    if len(a.seeds) < 2:
        print("lammps_hopper_stats: give at least 2 seeds", file=sys.stderr)
        return 2
    os.makedirs(a.out, exist_ok=True)
    w = {"lmp": [], "kdem": []}
    try:
        for seed in a.seeds:
            args = ["-var", "seed", str(seed)]
            for name, value in a.var:
                args += ["-var", name, value]
            d = os.path.join(a.out, f"seed{seed}")
            os.makedirs(d, exist_ok=True)
            lmp_text = run([a.lmp, "-in", SCRIPT, "-log", "none"] + args, os.path.join(d, "lmp.txt"), d)
            kdem_text = run([a.kdem, "lammps", SCRIPT, "--out", "kdem-out"] + args, os.path.join(d, "kdem.txt"), d)
            for code, text in (("lmp", lmp_text), ("kdem", kdem_text)):
                w[code].append(flow_rate(drain_rows(text)))
            print(f"seed {seed}: W lmp {w['lmp'][-1]:.4f}, kdem {w['kdem'][-1]:.4f} atoms/tau")
    except RuntimeError as e:
        print(f"lammps_hopper_stats: {e}", file=sys.stderr)
        return 2
    n = len(a.seeds)
    mean = {c: sum(v) / n for c, v in w.items()}
    var = {c: sum((x - mean[c]) ** 2 for x in v) / (n - 1) for c, v in w.items()}
    se2 = {c: var[c] / n for c in w}
    se = math.sqrt(se2["lmp"] + se2["kdem"])
    if se == 0:
        same = mean["lmp"] == mean["kdem"]
        print(f"W: lmp {mean['lmp']:.4f}, kdem {mean['kdem']:.4f}, no scatter: {'same' if same else 'differ'}")
        return 0 if same else 1
    t = (mean["kdem"] - mean["lmp"]) / se
    df = se ** 4 / sum(se2[c] ** 2 / (n - 1) for c in w if se2[c] > 0)
    crit = t95(df)
    print(f"W over {n} seeds: lmp {mean['lmp']:.4f} +- {math.sqrt(se2['lmp']):.4f}, "
          f"kdem {mean['kdem']:.4f} +- {math.sqrt(se2['kdem']):.4f} atoms/tau; "
          f"Welch t = {t:.3f} (df {df:.1f}, 95% critical {crit:.2f}): "
          f"{'the same distribution' if abs(t) < crit else 'DIFFER'}")
    return 0 if abs(t) < crit else 1


if __name__ == "__main__":
    sys.exit(main())
