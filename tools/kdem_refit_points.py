#!/usr/bin/env python3
"""Refit the power law W = C (a - d)^gamma of a study's fits.md points table with
the error models of docs/study-fits.md "Errors with few seeds", for a study
whose run folders are gone (only its fits.md is left, as for the studies under
docs/figures/): per series, gamma weighted by the seed means' standard errors
(what kdem before 2026-12-24 reported), weighted by the relative seed scatter
pooled over the series' openings, and unweighted (errors from the residuals).

The runs' own batch-means errors are not in fits.md, so the pooled model here is
its relative form (u_j = the point's mean, no floor): r^2 = sum_j sem_j^2 n_j
(n_j - 1) / m_j^2 / sum_j (n_j - 1), err_j = m_j r / sqrt(n_j). Its sigma of log
W is then the same at every opening, so its gamma is the unweighted one; only
its error differs (r, estimated from all openings, against the residuals).

  python3 tools/kdem_refit_points.py [--diameter D] FITS_MD
"""
import argparse
import math
import re
import sys

import numpy as np

ROW = re.compile(r"^\| (?P<point>[^|]+?) \| (?P<a>[^|]+) \| (?P<n>\d+) \| (?P<w>[-+.\deE]+)(?: ± (?P<e>[-+.\deE]+))? \|"
                 r"(?: (?P<sem>[-+.\deE]+) \|)?")


def fail(msg):
    sys.exit("kdem_refit_points: " + msg)


def read_points(path):
    """{series label: [(a, W, sem, n)]} from fits.md's "Flow rate per sweep point" table:
    the older table (W as mean ± sem) or the newer (W ± pooled error, then the sem)."""
    try:
        text = open(path).read()
    except OSError as e:
        fail("%s: %s" % (path, e))
    if "## Flow rate per sweep point" not in text:
        fail("%s has no 'Flow rate per sweep point' table (a kdem study's fits.md?)" % path)
    table = text.split("## Flow rate per sweep point", 1)[1].split("\n## ", 1)[0]
    newer = "W: sem over seeds" in table
    series = {}
    for line in table.splitlines():
        m = ROW.match(line)
        if not m or m.group("point") == "point":
            continue
        label = ", ".join(p for p in m.group("point").split(", ") if not p.startswith("opening=")) or "all"
        sem = m.group("sem") if newer else m.group("e")
        series.setdefault(label, []).append((float(m.group("a")), float(m.group("w")), float(sem or 0.0),
                                             int(m.group("n"))))
    if not series:
        fail("%s: the points table has no rows" % path)
    return series


def line_fit(x, y, sigma):
    """Weighted straight line y = c + gamma x: (gamma, its error, reduced chi2); sigma None:
    unweighted, the error scaled by the residual variance."""
    A = np.vstack([np.ones_like(x), x]).T
    s = np.ones_like(y) if sigma is None else sigma
    Aw, yw = A / s[:, None], y / s
    cov = np.linalg.inv(Aw.T @ Aw)
    p = cov @ Aw.T @ yw
    chi2r = float(np.sum(((A @ p - y) / s) ** 2)) / (len(y) - 2)
    if sigma is None:
        cov = cov * chi2r
    return float(p[1]), math.sqrt(cov[1, 1]), chi2r


def refit(points, d):
    pts = [p for p in points if p[0] - d > 0 and p[1] > 0]
    if len(pts) < 3:
        return None
    a, w, sem, n = (np.array(v, dtype=float) for v in zip(*pts))
    x, y = np.log(a - d), np.log(w)
    dof = float(np.sum(n - 1))
    out = {"openings": len(pts), "seeds": int(n.min())}
    out["sem"] = line_fit(x, y, sem / w) if np.all(sem > 0) else None
    if dof > 0:
        r = math.sqrt(float(np.sum(sem ** 2 * n * (n - 1) / w ** 2)) / dof)
        out["pooled"] = line_fit(x, y, np.full_like(y, r) / np.sqrt(n)) + (r,)
    else:
        out["pooled"] = None
    out["unweighted"] = line_fit(x, y, None)
    return out


def cell(fit):
    return "%.4f ± %.2g (%.3g)" % fit[:3] if fit else "-"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("fits_md")
    ap.add_argument("--diameter", type=float, default=1.0, help="d in a - d (default 1)")
    args = ap.parse_args()
    print("| series | openings | seeds | gamma, sem-weighted (reduced chi2) | gamma, pooled relative "
          "(reduced chi2) | r | gamma, unweighted (residual variance) |")
    print("|---|---|---|---|---|---|---|")
    for label, points in read_points(args.fits_md).items():
        f = refit(points, args.diameter)
        if f is None:
            print("| %s | %d | - | not fitted: fewer than 3 openings with W > 0 | - | - | - |" % (label, len(points)))
            continue
        r = "%.4g" % f["pooled"][3] if f["pooled"] else "-"
        print("| %s | %d | %d | %s | %s | %s | %.4f ± %.2g |" % (label, f["openings"], f["seeds"], cell(f["sem"]),
                                                               cell(f["pooled"]), r, *f["unweighted"][:2]))


if __name__ == "__main__":
    main()
