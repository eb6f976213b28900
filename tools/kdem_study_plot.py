#!/usr/bin/env python3
"""Figures of a `kdem study` output folder (called by kdem study; also by hand):

  python3 tools/kdem_study_plot.py OUT

reads OUT/study.h5 and writes, like the study's figures:
  flow_rate.png        W against a - d on log-log axes, power-law fit per series (solid)
                       and Beverloo fit (dashed)
  packing.png          packing fraction at the opening against a, with B (1 - C exp(-a/L))
  exit_profiles.png    h = v^2/2g against x for every opening (one panel per series), with
                       the seed-to-seed standard deviation as bars
  exit_collapse.png    the same against x/a (left) and h/a against x/a (right), with the
                       parabola and A (1 - B exp(-C (|X| - 1))) fits
  velocity_fields.png  time- and seed-averaged speed maps for a = 14 and 22 (else the two
                       largest openings) at every series, colour bar, 10% / 50% curves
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


def per_opening_panels(series, xkey, ykey, xlabel, ylabel, out, name, errkey=None):
    """One panel per series, one line per opening (exit profiles, centre line); with
    errkey, error bars from that dataset."""
    n = len(series)
    fig, axes = plt.subplots(1, max(n, 1), figsize=(4 * max(n, 1), 3.5), squeeze=False)
    for i, s in enumerate(series):
        ax = axes[0][i]
        pts = s["points"]
        for k in sorted(pts.keys(), key=int):
            p = pts[k]
            if xkey in p and errkey and errkey in p:
                ax.errorbar(p[xkey][:], p[ykey][:], yerr=p[errkey][:], fmt="-", capsize=1.5, elinewidth=0.6,
                            label="a = %g" % p.attrs["opening"])
            elif xkey in p:
                ax.plot(p[xkey][:], p[ykey][:], "-", label="a = %g" % p.attrs["opening"])
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(text(s.attrs["label"]), fontsize=9)
        ax.legend(fontsize=6)
    save(fig, out, name)


def field_openings(series):
    """The openings drawn in velocity_fields.png: 14 and 22 when swept, else the two largest."""
    openings = sorted({float(s["points"][k].attrs["opening"]) for s in series for k in s["points"].keys()})
    pick = [a for a in (14.0, 22.0) if a in openings]
    return pick if len(pick) == 2 else openings[-2:]


def velocity_fields(series, out):
    """Seed-averaged speed maps, one row per series (every mu_W), one column per chosen
    opening, with a colour bar and the 10% / 50% curves; where the pile was too low
    for the bulk band the panel says so instead of drawing curves."""
    openings = field_openings(series)
    fig, axes = plt.subplots(len(series), len(openings), figsize=(4.6 * len(openings), 3.6 * len(series)),
                             squeeze=False, constrained_layout=True)
    for i, s in enumerate(series):
        by_a = {float(s["points"][k].attrs["opening"]): s["points"][k] for k in s["points"].keys()}
        for j, a in enumerate(openings):
            ax = axes[i][j]
            ax.set_title("%s, a = %g" % (text(s.attrs["label"]), a), fontsize=8)
            p = by_a.get(a)
            if p is None or "field_speed" not in p:
                ax.text(0.5, 0.5, "not run", ha="center", transform=ax.transAxes)
                continue
            sp = p["field_speed"][:]
            cell = float(p.attrs["field_cell"])
            im = ax.imshow(sp, origin="lower", extent=(0, sp.shape[1] * cell, 0, sp.shape[0] * cell),
                           aspect="equal", cmap="viridis")
            fig.colorbar(im, ax=ax, label="|<v>| (d / tau)", shrink=0.8)
            if int(p.attrs.get("field_band_in_pile", 0)):
                cx = p["field_curve_x"][:]
                ax.plot(cx, p["field_curve10_y"][:], "w-", lw=1, label="> 1.1 bulk")
                ax.plot(cx, p["field_curve50_y"][:], "r-", lw=1, label="> 1.5 bulk")
                ax.legend(fontsize=6, loc="upper right")
            else:
                ax.text(0.5, 0.97, "pile too low for the bulk band\n(1.5a..2.5a): no 10% / 50% curves",
                        ha="center", va="top", fontsize=7, transform=ax.transAxes,
                        bbox=dict(facecolor="white", alpha=0.8, edgecolor="none"))
            ax.set_xlabel("x (d)")
            ax.set_ylabel("y (d)")
    save(fig, out, "velocity_fields.png")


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
                           "exit_profiles.png", errkey="exit_h_sd")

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
            velocity_fields(series, out)

        per_opening_panels(series, "centre_y", "centre_ay", "y", "a_y on the centre line", out, "centreline.png")
        if any("stress_y" in s["points"][k] for s in series for k in s["points"].keys()):
            per_opening_panels(series, "stress_y", "stress_yy", "y (slab centre)",
                               "sigma_yy (contact + kinetic), compressive > 0", out, "stress.png")

if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
