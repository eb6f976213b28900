#!/usr/bin/env python3
"""At what depth does wall friction stop setting the exponent? (docs/study.md, "From 2D to 3D")

  python3 tools/kdem_depth.py [--plot OUT.png] [--sigmas N] DEPTH_STUDY

DEPTH_STUDY is an analysed kdem study that sweeps hopper.depth and hopper.mu_wall
(studies/depth.toml). From its exponents.csv (one gamma of W = C (a - d)^gamma per
depth and mu_W, the pooled-weighted fit with its error) and study.h5 (replicas/) it
prints two markdown tables:
  - per depth, gamma at each mu_W and, for every pair of mu_W, their difference in
    units of the combined error; then the answer: the smallest swept depth from
    which, at it and every deeper depth, every pair agrees within N combined
    errors (--sigmas, default 2), or that no swept depth does;
  - W per unit depth (spheres per tau per d of depth, the seeds' mean and its
    standard error) at each opening, per depth and mu_W: how the prefactor moves.
--plot draws gamma against depth per mu_W and W/depth against a - d per depth
(needs python3-matplotlib).
"""
import csv
import math
import os
import sys

DEPTH = "hopper.depth"


def fail(message):
    sys.exit("kdem_depth.py: " + message)


def read_exponents(study):
    """{(depth, mu_W): (gamma, error)} of exponents.csv."""
    path = os.path.join(study, "exponents.csv")
    out = {}
    try:
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                if DEPTH not in r:
                    fail("%s has no %s column: a study that does not sweep the depth" % (path, DEPTH))
                key = (float(r[DEPTH]), float(r["mu_wall"]))
                if key in out:
                    fail("%s: two series at depth %g, mu_W %g (a study that sweeps a third axis: one table per "
                         "value of it)" % (path, key[0], key[1]))
                out[key] = (float(r["gamma"]), float(r["gamma_err"]))
    except (OSError, KeyError, ValueError) as e:
        fail("%s: %s (need the exponents.csv of an analysed kdem study)" % (path, e))
    if not out:
        fail("%s holds no series" % path)
    return out


def read_replicas(study):
    """{column: list} of study.h5's analysed replicas."""
    try:
        import h5py
    except ImportError:
        fail("needs h5py (Debian: python3-h5py)")
    path = os.path.join(study, "study.h5")
    try:
        with h5py.File(path, "r") as f:
            g = f["replicas"]
            cols = {k: [float(v) for v in g[k][()]] for k in g.keys()}
    except (OSError, KeyError) as e:
        fail("%s: %s (need an analysed kdem study: kdem study FILE --analyse)" % (path, e))
    if "axis_" + DEPTH not in cols:
        fail("%s: the replicas have no %s axis" % (path, DEPTH))
    n = len(cols.get("flow_rate", []))
    keep = [i for i in range(n) if cols["analysed"][i]] if "analysed" in cols else list(range(n))
    return {k: [v[i] for i in keep] for k, v in cols.items()}


def agreement(gammas, sigmas):
    """Per depth: [(mu_a, mu_b, difference, combined error)]; and the answer depth (None: none)."""
    depths = sorted({d for d, _ in gammas})
    pairs = {}
    for d in depths:
        mus = sorted(m for dd, m in gammas if dd == d)
        pairs[d] = []
        for i, a in enumerate(mus):
            for b in mus[i + 1:]:
                ga, gb = gammas[(d, a)], gammas[(d, b)]
                pairs[d].append((a, b, gb[0] - ga[0], math.hypot(ga[1], gb[1])))
    agree = {d: all(abs(p[2]) <= sigmas * p[3] for p in pairs[d]) and bool(pairs[d]) for d in depths}
    answer = None
    for d in reversed(depths):
        if not agree[d]:
            break
        answer = d
    return depths, pairs, answer


def w_per_depth(rows):
    """{(depth, mu_W, opening): (mean W / depth, its standard error, seeds)}."""
    groups = {}
    for i in range(len(rows["flow_rate"])):
        d = rows["axis_" + DEPTH][i]
        groups.setdefault((d, rows["mu_wall"][i], rows["opening"][i]), []).append(rows["flow_rate"][i] / d)
    out = {}
    for key, ws in groups.items():
        m = sum(ws) / len(ws)
        sem = math.sqrt(sum((w - m) ** 2 for w in ws) / (len(ws) - 1) / len(ws)) if len(ws) > 1 else float("nan")
        out[key] = (m, sem, len(ws))
    return out


def table(gammas, wd, sigmas):
    depths, pairs, answer = agreement(gammas, sigmas)
    mus = sorted({m for _, m in gammas})
    lines = ["| depth (d) | " + " | ".join("gamma, mu_W = %g" % m for m in mus) + " | differences |",
             "|---" * (len(mus) + 2) + "|"]
    for d in depths:
        cells = ["%.3f ± %.3f" % gammas[(d, m)] if (d, m) in gammas else "-" for m in mus]
        diffs = "; ".join("%g vs %g: %+.3f ± %.3f (%.1f sigma)" % (a, b, dg, e, abs(dg) / e if e > 0 else math.inf)
                          for a, b, dg, e in pairs[d])
        lines.append("| %g | %s | %s |" % (d, " | ".join(cells), diffs or "-"))
    if answer is None:
        lines.append("\nAt no swept depth do the exponents of every mu_W agree within %g combined errors "
                     "(and at every deeper one): the friction dependence persists to depth %g." % (sigmas, depths[-1]))
    elif answer == depths[0]:
        lines.append("\nAt every swept depth (from %g) the exponents of every mu_W agree within %g combined errors."
                     % (answer, sigmas))
    else:
        before = depths[depths.index(answer) - 1]
        lines.append("\nFrom depth %g on (at it and every deeper swept depth) the exponents of every mu_W agree "
                     "within %g combined errors, and at %g they do not: the friction dependence disappears between "
                     "%g and %g d." % (answer, sigmas, before, before, answer))
    openings = sorted({k[2] for k in wd})
    lines += ["", "| depth (d) | mu_W | " + " | ".join("W/depth, a = %g" % a for a in openings) + " |",
              "|---" * (len(openings) + 2) + "|"]
    for d in depths:
        for m in mus:
            cells = []
            for a in openings:
                v = wd.get((d, m, a))
                cells.append("-" if v is None else ("%.3f" % v[0] if v[2] < 2 else "%.3f ± %.3f" % v[:2]))
            lines.append("| %g | %g | %s |" % (d, m, " | ".join(cells)))
    return "\n".join(lines), depths, answer


def plot(gammas, wd, out):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        fail("--plot needs matplotlib (Debian: python3-matplotlib)")
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.4))
    mus = sorted({m for _, m in gammas})
    for k, m in enumerate(mus):
        pts = sorted((d, g) for (d, mm), g in gammas.items() if mm == m)
        ax.errorbar([p[0] for p in pts], [p[1][0] for p in pts], yerr=[p[1][1] for p in pts], fmt="o-",
                    capsize=3, color="C%d" % k, label="mu_W = %g" % m)
    ax.set_xscale("log")
    ax.set_xticks(sorted({d for d, _ in gammas}))
    ax.get_xaxis().set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax.get_xaxis().set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("hopper depth (sphere diameters d)")
    ax.set_ylabel("exponent gamma of W = C (a - d)^gamma")
    ax.set_title("The exponent against depth", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    depths = sorted({k[0] for k in wd})
    for k, d in enumerate(depths):
        for j, m in enumerate(mus):
            pts = sorted((a, v) for (dd, mm, a), v in wd.items() if dd == d and mm == m)
            bx.errorbar([p[0] - 1 for p in pts], [p[1][0] for p in pts],
                        yerr=[0 if math.isnan(p[1][1]) else p[1][1] for p in pts], fmt="os"[j % 2] + "-:"[j % 2],
                        color="C%d" % k, capsize=2, label="depth %g, mu_W = %g" % (d, m))
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("a - d (reduced units, d = 1)")
    bx.set_ylabel("W / depth (spheres per tau per d)")
    bx.set_title("Flow rate per unit depth", fontsize=10)
    bx.legend(fontsize=6)
    fig.tight_layout()
    part = out + ".part.png"
    fig.savefig(part, dpi=120)
    os.replace(part, out)


def main(argv):
    out, sigmas, args = None, 2.0, []
    it = iter(argv)
    for a in it:
        if a == "--plot":
            out = next(it, None) or fail("--plot needs a file name")
        elif a == "--sigmas":
            try:
                sigmas = float(next(it, ""))
            except ValueError:
                fail("--sigmas needs a positive number")
            if not sigmas > 0:
                fail("--sigmas needs a positive number")
        elif a.startswith("-"):
            fail("unknown option %s (usage: kdem_depth.py [--plot OUT.png] [--sigmas N] DEPTH_STUDY)" % a)
        else:
            args.append(a)
    if len(args) != 1:
        fail("usage: kdem_depth.py [--plot OUT.png] [--sigmas N] DEPTH_STUDY")
    gammas = read_exponents(args[0])
    wd = w_per_depth(read_replicas(args[0]))
    text, _, _ = table(gammas, wd, sigmas)
    print(text)
    if out:
        plot(gammas, wd, out)


if __name__ == "__main__":
    main(sys.argv[1:])
