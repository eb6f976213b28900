#!/usr/bin/env python3
"""Figures of a `kdem study` output folder (called by kdem study; also by hand):

  python3 tools/kdem_study_plot.py OUT

reads OUT/study.h5 and writes, like the study's figures:
  flow_rate.png        W against a - d on log-log axes, power-law fit per series (solid)
                       and Beverloo fit (dashed)
  packing.png          packing fraction at the opening against a, with B (1 - C exp(-a/L))
  exit_profiles.png    h = v^2/2g against x for every opening (one panel per series)
  exit_collapse.png    the same against x/a (left) and h/a against x/a (right), with the
                       parabola and A (1 - B exp(-C (|X| - 1))) fits
  velocity_fields.png  time- and seed-averaged speed maps of the first series' openings
  centreline.png       a_y = v_y dv_y/dy along the centre line against y
  stress.png           sigma_yy during the drain against height (when the runs measured it)
Needs python3-matplotlib, python3-h5py and python3-numpy (Debian packages).
"""
import os
import sys

try:
    import h5py
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
except ImportError as e:  # pragma: no cover
    sys.exit("kdem_study_plot.py needs python3-matplotlib, python3-h5py and python3-numpy: %s" % e)


def text(value):
    """HDF5 string attributes come back as bytes from some h5py versions."""
    return value.decode() if isinstance(value, bytes) else str(value)


def fit_params(group):
    return {k: float(group.attrs[k]) for k in group.attrs if not k.endswith("_err")
            and k not in ("chi2", "dof", "points", "converged", "note")}


def converged(group):
    return int(group.attrs.get("converged", 0)) == 1 and len(fit_params(group)) > 0


def save(fig, out, name):
    path = os.path.join(out, name)
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    os.replace(tmp, path)
    plt.close(fig)


def per_opening_panels(series, xkey, ykey, xlabel, ylabel, out, name):
    """One panel per series, one line per opening (exit profiles, centre line)."""
    n = len(series)
    fig, axes = plt.subplots(1, max(n, 1), figsize=(4 * max(n, 1), 3.5), squeeze=False)
    for i, s in enumerate(series):
        ax = axes[0][i]
        pts = s["points"]
        for k in sorted(pts.keys(), key=int):
            p = pts[k]
            if xkey in p:
                ax.plot(p[xkey][:], p[ykey][:], "-", label="a = %g" % p.attrs["opening"])
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(text(s.attrs["label"]), fontsize=9)
        ax.legend(fontsize=6)
    save(fig, out, name)


def main(out):
    with h5py.File(os.path.join(out, "study.h5"), "r") as f:
        n = int(f["/series"].attrs["count"])
        series = [f["/series/%d" % i] for i in range(n)]
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]

        fig, ax = plt.subplots(figsize=(6, 4.5))
        for i, s in enumerate(series):
            c = colors[i % len(colors)]
            d = float(s.attrs["diameter"])
            a = s["opening"][:]
            w = s["flow_rate"][:]
            werr = s["flow_rate_sem"][:]
            ax.errorbar(a - d, w, yerr=werr, fmt="o", color=c, label=text(s.attrs["label"]))
            xs = np.linspace(max((a - d).min() * 0.9, 1e-3), (a - d).max() * 1.1, 100)
            if converged(s["power_law"]):
                p = fit_params(s["power_law"])
                ax.plot(xs, p["C"] * xs ** p["gamma"], "-", color=c,
                        label="gamma = %.3f ± %.3f" % (p["gamma"], float(s["power_law"].attrs["gamma_err"])))
            if converged(s["beverloo"]):
                p = fit_params(s["beverloo"])
                aa = xs + d
                ok = aa - p["k"] * d > 0
                ax.plot(xs[ok], p["W0"] * (aa[ok] - p["k"] * d) ** 1.5, "--", color=c, lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("a - d")
        ax.set_ylabel("W (spheres / tau)")
        ax.set_title("Flow rate: power law (solid), Beverloo (dashed)")
        ax.legend(fontsize=7)
        save(fig, out, "flow_rate.png")

        fig, ax = plt.subplots(figsize=(6, 4.5))
        for i, s in enumerate(series):
            c = colors[i % len(colors)]
            a = s["opening"][:]
            ax.errorbar(a, s["packing_fraction"][:], yerr=s["packing_fraction_sem"][:], fmt="o", color=c,
                        label=text(s.attrs["label"]))
            if converged(s["packing_fit"]):
                p = fit_params(s["packing_fit"])
                xs = np.linspace(a.min(), a.max(), 100)
                ax.plot(xs, p["B"] * (1 - p["C"] * np.exp(-xs / p["L"])), "-", color=c)
        ax.set_xlabel("opening a")
        ax.set_ylabel("packing fraction at the opening")
        ax.legend(fontsize=7)
        save(fig, out, "packing.png")

        per_opening_panels(series, "exit_x", "exit_h", "x from the opening centre", "h = v^2 / 2g", out,
                           "exit_profiles.png")

        fig, axes = plt.subplots(n, 2, figsize=(9, 3.2 * n), squeeze=False)
        for i, s in enumerate(series):
            for j, name in enumerate(("collapse_x", "collapse_xh")):
                ax = axes[i][j]
                g = s[name]
                X, H = g["X"][:], g["H"][:]
                if len(X):
                    idx = g["opening_index"][:]
                    for o in np.unique(idx):
                        m = idx == o
                        ax.plot(X[m], H[m], ".", ms=3)
                    xs = np.linspace(X.min(), X.max(), 200)
                    if converged(g["parabola"]):
                        p = fit_params(g["parabola"])
                        ax.plot(xs, p["p0"] + p["p1"] * xs + p["p2"] * xs ** 2, "k-", lw=1, label="parabola")
                    if converged(g["exponential"]):
                        p = fit_params(g["exponential"])
                        ax.plot(xs, p["A"] * (1 - p["B"] * np.exp(-p["C"] * (np.abs(xs) - 1))), "r--", lw=1,
                                label="A (1 - B exp(-C (|X| - 1)))")
                    ax.legend(fontsize=6)
                ax.set_xlabel("x / a")
                ax.set_ylabel("h / a" if j else "h")
                ax.set_title("%s, quality %.3g" % (text(s.attrs["label"]), float(g.attrs["quality"])), fontsize=8)
        save(fig, out, "exit_collapse.png")

        if n:
            pts = series[0]["points"]
            keys = sorted(pts.keys(), key=int)
            fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.5), squeeze=False)
            for j, k in enumerate(keys):
                p = pts[k]
                ax = axes[0][j]
                if "field_speed" in p:
                    sp = p["field_speed"][:]
                    cell = float(p.attrs["field_cell"])
                    ax.imshow(sp, origin="lower", extent=(0, sp.shape[1] * cell, 0, sp.shape[0] * cell),
                              aspect="equal", cmap="viridis")
                ax.set_title("a = %g" % p.attrs["opening"], fontsize=8)
                ax.set_xlabel("x")
            axes[0][0].set_ylabel("y")
            fig.suptitle("speed, %s" % text(series[0].attrs["label"]), fontsize=9)
            save(fig, out, "velocity_fields.png")

        per_opening_panels(series, "centre_y", "centre_ay", "y", "a_y on the centre line", out, "centreline.png")
        if any("stress_y" in s["points"][k] for s in series for k in s["points"].keys()):
            per_opening_panels(series, "stress_y", "stress_yy", "y (slab centre)",
                               "sigma_yy (contact + kinetic), compressive > 0", out, "stress.png")

if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
