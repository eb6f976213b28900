#!/usr/bin/env python3
"""Where does the band stop mattering? (docs/study.md, "The open questions")

  python3 tools/kdem_band_height.py [--plot OUT.png] [--band MU] [--bulk MU] BAND_STUDY UNIFORM_STUDY

BAND_STUDY is a kdem study that sweeps hopper.band_height (studies/band-height.toml:
band_mu below band_height, mu_wall above it); UNIFORM_STUDY one that holds the uniform
linings of its bulk and of its band friction (hopper.mu_wall swept, no band) at the same
openings and seeds, analysed over those openings and seeds alone so that its gammas
are fitted as the band study's are. From each study.h5 (replicas/) and exponents.csv
it prints one markdown table: per band height (0 is the uniform bulk lining, "top" the
uniform band lining) W at each opening with its run's error, the fraction
f = (W - W_bulk) / (W_band - W_bulk) of the way from the bulk's W to the band's (0: the
band does nothing, 1: the band alone sets W) and gamma +- its error. --band and
--bulk give the two frictions where the band study's replica.json files do not.
--plot draws f against band height per opening and gamma against band height, with
the two uniform linings (needs python3-matplotlib).
"""
import csv
import glob
import json
import math
import os
import sys


def fail(message):
    sys.exit("kdem_band_height.py: " + message)


def read_replicas(study):
    """{column: list} of study.h5's replicas group, the analysed replicas only."""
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
    n = len(cols.get("flow_rate", []))
    keep = [i for i in range(n) if cols["analysed"][i]] if "analysed" in cols else list(range(n))
    return {k: [v[i] for i in keep] for k, v in cols.items()}


def read_exponents(study, axis):
    """{axis value: (gamma, error, openings, seeds)} of exponents.csv."""
    path = os.path.join(study, "exponents.csv")
    out = {}
    try:
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                if float(r[axis]) in out:
                    fail("%s: more than one series at %s = %s (a study that sweeps another axis too: one table per "
                         "band friction and bulk)" % (path, axis, r[axis]))
                out[float(r[axis])] = (float(r["gamma"]), float(r["gamma_err"]), int(r["n_openings"]),
                                       int(r["n_seeds"]))
    except (OSError, KeyError, ValueError) as e:
        fail("%s: %s (need the exponents.csv of a study with a %s column)" % (path, e, axis))
    return out


def band_friction(study):
    """The band study's hopper.band_mu from its replicas' overrides (None when absent)."""
    for rec in sorted(glob.glob(os.path.join(study, "replicas", "*", "replica.json"))):
        try:
            for o in json.load(open(rec)).get("overrides", []):
                if o.startswith("hopper.band_mu="):
                    return float(o.split("=", 1)[1])
        except (OSError, ValueError):
            continue
    return None


def flow_rates(rows, where):
    """{(opening, seed): (W, W_err)} of the replicas for which where(i) holds."""
    return {(rows["opening"][i], rows["seed"][i]): (rows["flow_rate"][i], rows["flow_rate_err"][i])
            for i in range(len(rows["flow_rate"])) if where(i)}


def fraction(w, bulk, band):
    """f = (W - W_bulk) / (W_band - W_bulk) and its error from the three runs' errors."""
    span = band[0] - bulk[0]
    f = (w[0] - bulk[0]) / span
    err = math.sqrt(w[1] ** 2 + (1 - f) ** 2 * bulk[1] ** 2 + f ** 2 * band[1] ** 2) / abs(span)
    return f, err


def tabulate(band_study, uniform_study, band_mu, bulk_mu):
    """The rows of the table: (label, height, {opening: (W, err, f, f_err)}, gamma tuple)."""
    rows = read_replicas(band_study)
    if "axis_hopper.band_height" not in rows:
        fail("%s sweeps no hopper.band_height" % band_study)
    if len(set(rows.get("axis_hopper.band_mu", []))) > 1:
        fail("%s sweeps hopper.band_mu too: this table takes one band friction" % band_study)
    uni = read_replicas(uniform_study)
    bulk = flow_rates(uni, lambda i: uni["mu_wall"][i] == bulk_mu)
    band = flow_rates(uni, lambda i: uni["mu_wall"][i] == band_mu)
    heights = sorted(set(rows["axis_hopper.band_height"]))
    keys = sorted(flow_rates(rows, lambda i: True))
    missing = [k for k in keys if k not in bulk or k not in band]
    if missing:
        fail("%s has no uniform mu_wall %g and %g run at (opening, seed) %s" % (uniform_study, bulk_mu, band_mu,
                                                                                 missing))
    gammas = read_exponents(band_study, "hopper.band_height")
    uniform_gammas = read_exponents(uniform_study, "mu_wall")
    table = []
    for label, h, runs in ([("0 (uniform %g)" % bulk_mu, 0.0, bulk)] +
                           [("%g" % h, h, flow_rates(rows, lambda i, h=h: rows["axis_hopper.band_height"][i] == h))
                            for h in heights] + [("top (uniform %g)" % band_mu, math.inf, band)]):
        cells = {}
        for key in keys:
            if h in (0.0, math.inf):  # the references themselves: f is 0 or 1 by definition
                cells[key] = runs[key] + (0.0 if h == 0 else 1.0, None)
            elif key in runs:
                cells[key] = runs[key] + fraction(runs[key], bulk[key], band[key])
        g = uniform_gammas.get(bulk_mu) if h == 0 else uniform_gammas.get(band_mu) if h == math.inf else gammas.get(h)
        table.append((label, h, cells, g))
    return keys, table


def plot(keys, table, band_mu, bulk_mu, out):
    """f per opening and gamma against the band height."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        fail("--plot needs matplotlib (Debian: python3-matplotlib)")
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.4))
    bands = [t for t in table if 0 < t[1] < math.inf]
    for key in keys:
        pts = [(t[1], t[2][key][2], t[2][key][3]) for t in bands if key in t[2]]
        ax.errorbar([p[0] for p in pts], [p[1] for p in pts], yerr=[p[2] for p in pts], fmt="o-", capsize=3,
                    label="a = %g, seed %g" % key)
    ax.axhline(0, color="0.5", ls="--", label="uniform %g (no band)" % bulk_mu)
    ax.axhline(1, color="0.2", ls=":", label="uniform %g (band to the top)" % band_mu)
    ax.set_xlabel("band height (sphere diameters d)")
    ax.set_ylabel("f = (W - W_bulk) / (W_band - W_bulk)")
    ax.set_title("Flow rate: how much of the band's effect", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    g = [(t[1], t[3]) for t in bands if t[3]]
    bx.errorbar([p[0] for p in g], [p[1][0] for p in g], yerr=[p[1][1] for p in g], fmt="s-", capsize=3,
                color="C3", label="band %g below the height, %g above" % (band_mu, bulk_mu))
    for t, style in ((table[0], "--"), (table[-1], ":")):
        if t[3]:
            bx.axhspan(t[3][0] - t[3][1], t[3][0] + t[3][1], color="0.8", alpha=0.5)
            bx.axhline(t[3][0], color="0.3", ls=style, label="%s: %.3f ± %.3f" % (t[0], t[3][0], t[3][1]))
    for axis in (ax, bx):  # the swept heights as plain numbers on the log axis
        axis.set_xscale("log")
        axis.set_xticks([t[1] for t in bands])
        axis.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        axis.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    bx.set_xlabel("band height (sphere diameters d)")
    bx.set_ylabel("exponent gamma of W = C (a - d)^gamma")
    bx.set_title("The exponent over the openings", fontsize=10)
    bx.legend(fontsize=8)
    bx.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out + ".part", dpi=110, format="png")  # then renamed: no half-written figure
    os.replace(out + ".part", out)


def main(argv):
    opts = {"--plot": None, "--band": None, "--bulk": None}
    while len(argv) >= 2 and argv[0] in opts:
        opts[argv[0]] = argv[1]
        argv = argv[2:]
    if len(argv) != 2:
        sys.exit(__doc__)
    band_study, uniform_study = argv
    try:
        band_mu = float(opts["--band"]) if opts["--band"] else band_friction(band_study)
        bulk_mu = float(opts["--bulk"]) if opts["--bulk"] else None
    except ValueError:
        fail("--band and --bulk take a friction coefficient (a number)")
    if band_mu is None:
        fail("%s: no hopper.band_mu in its replicas' overrides: give it with --band" % band_study)
    if bulk_mu is None:
        bulks = set(read_replicas(band_study).get("mu_wall", []))
        if len(bulks) != 1:
            fail("%s: %d bulk frictions (mu_wall) in one band study: give one with --bulk" % (band_study, len(bulks)))
        bulk_mu = bulks.pop()
    keys, table = tabulate(band_study, uniform_study, band_mu, bulk_mu)
    print("| band height | " + " | ".join("W, f at a = %g (seed %g)" % k for k in keys) + " | gamma |")
    print("|---" * (len(keys) + 2) + "|")
    for label, _, cells, g in table:
        w = [("%.2f ± %.2f, f = %.2f ± %.2f" % cells[k] if cells[k][3] is not None else
              "%.2f ± %.2f, f = %g" % cells[k][:3]) if k in cells else "" for k in keys]
        gamma = "%.3f ± %.3f (%d openings, %d seed(s))" % g if g else "(not fitted)"
        print("| %s | %s | %s |" % (label, " | ".join(w), gamma))
    if opts["--plot"]:
        plot(keys, table, band_mu, bulk_mu, opts["--plot"])


if __name__ == "__main__":
    main(sys.argv[1:])
