#!/usr/bin/env python3
"""The wall linings of several studies side by side (docs/study.md, "Hybrid linings"):

  python3 tools/kdem_linings.py [--openings N] [--plot OUT.png] STUDY_DIR_OR_EXPONENTS_CSV ...

reads each study's exponents.csv (kdem study's power-law fit W = C (a - d)^gamma per
series) and prints one markdown table of every lining: the front/back wall friction
near the opening (band_mu below band_height; mu_wall without a band) and in the bulk
(mu_wall), gamma +- its error, openings and seeds. Rows with another number of openings
than --openings (default: every row) are left out, so that exponents fitted over the
same openings are compared. Then, for every hybrid (band and bulk differ) whose band and
bulk frictions both appear as uniform linings, the distance of its gamma from each in
units of the combined error, and which one it is closer to. --plot draws gamma +- error
of every lining against its friction near the opening (needs python3-matplotlib): the
uniform linings joined by a line, each hybrid a marker labelled with its bulk friction,
so a hybrid that sits on the uniform curve at its band friction is one whose exponent
the opening sets.
"""
import csv
import math
import os
import sys


def read_linings(path):
    """Rows of one exponents.csv as dicts with the lining's frictions."""
    if os.path.isdir(path):
        path = os.path.join(path, "exponents.csv")
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            bulk = float(r["mu_wall"])
            # A study without a band_mu axis has uniform linings (or a band it sets
            # in its [scene], which exponents.csv does not show: not for this table).
            band = float(r["hopper.band_mu"]) if r.get("hopper.band_mu") else bulk
            rows.append({"source": path, "band": band, "bulk": bulk, "gamma": float(r["gamma"]),
                         "err": float(r["gamma_err"]), "openings": int(r["n_openings"]),
                         "seeds": int(r["n_seeds"])})
    return rows


def compare(rows):
    """Lines saying how far each hybrid's gamma lies from the uniform linings of its
    band and of its bulk friction, in combined standard errors."""
    uniform = {r["bulk"]: r for r in rows if r["band"] == r["bulk"]}
    out = []
    for h in rows:
        if h["band"] == h["bulk"] or h["band"] not in uniform or h["bulk"] not in uniform:
            continue
        d = {}
        for where, mu in (("opening", h["band"]), ("bulk", h["bulk"])):
            u = uniform[mu]
            d[where] = abs(h["gamma"] - u["gamma"]) / math.hypot(h["err"], u["err"])
        closer = "opening" if d["opening"] < d["bulk"] else "bulk"
        out.append("band %g, bulk %g: gamma %.3f +- %.3f is %.1f sigma from the uniform %g (the band's) and "
                   "%.1f sigma from the uniform %g (the bulk's): closer to the %s's friction"
                   % (h["band"], h["bulk"], h["gamma"], h["err"], d["opening"], h["band"], d["bulk"], h["bulk"],
                      closer))
    return out


def plot(rows, out):
    """gamma against the friction near the opening: uniform linings and hybrids."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        sys.exit("kdem_linings.py: --plot needs matplotlib (Debian: python3-matplotlib)")
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    uniform = sorted((r for r in rows if r["band"] == r["bulk"]), key=lambda r: r["band"])
    if uniform:
        ax.errorbar([r["band"] for r in uniform], [r["gamma"] for r in uniform],
                    yerr=[r["err"] for r in uniform], fmt="o-", color="0.3", capsize=3,
                    label="uniform lining (band = bulk)")
    markers = ["s", "D", "^", "v", "P", "X"]
    for k, h in enumerate(r for r in rows if r["band"] != r["bulk"]):
        ax.errorbar([h["band"]], [h["gamma"]], yerr=[h["err"]], fmt=markers[k % len(markers)], capsize=3,
                    markersize=8, label="band %g, bulk %g: gamma = %.3f ± %.3f" % (h["band"], h["bulk"],
                                                                                  h["gamma"], h["err"]))
    ax.set_xlabel("wall friction near the opening, mu_W (band)")
    ax.set_ylabel("exponent gamma of W = C (a - d)^gamma")
    ax.set_title("Wall linings: the exponent against the friction at the opening", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out + ".part", dpi=120, format="png")  # then renamed: no half-written figure
    os.replace(out + ".part", out)


def main(argv):
    openings = None
    out = None
    while len(argv) >= 2 and argv[0] in ("--openings", "--plot"):
        if argv[0] == "--openings":
            try:
                openings = int(argv[1])
            except ValueError:
                sys.exit("kdem_linings.py: --openings takes a whole number, not '%s'" % argv[1])
        else:
            out = argv[1]
        argv = argv[2:]
    if not argv:
        sys.exit(__doc__)
    rows = []
    for p in argv:
        try:
            rows += read_linings(p)
        except (OSError, KeyError, ValueError) as e:
            sys.exit("kdem_linings.py: %s: %s (need a kdem study folder or its exponents.csv)" % (p, e))
    if openings is not None:
        rows = [r for r in rows if r["openings"] == openings]
    rows.sort(key=lambda r: (r["band"] != r["bulk"], r["band"], r["bulk"]))
    print("| near the opening (band) | bulk | gamma | openings | seeds | from |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print("| %g | %g | %.3f ± %.3f | %d | %d | %s |" % (r["band"], r["bulk"], r["gamma"], r["err"],
                                                           r["openings"], r["seeds"], r["source"]))
    for line in compare(rows):
        print("\n- " + line)
    if out:
        if not rows:
            sys.exit("kdem_linings.py: no lining to plot")
        plot(rows, out)


if __name__ == "__main__":
    main(sys.argv[1:])
