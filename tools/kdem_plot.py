#!/usr/bin/env python3
"""kdem plot OUT: PNG figures of a hopper run (OUT/run.h5) into OUT/plots/.

Figures: fill percentage with the flow-rate fit, dN/dt, exit profile h(x) with
the standard deviation per bin as bars, the exit samples (h of every sphere in
the opening box at every flow sample, against x, coloured by speed, with the
mean and standard deviation per bin: exit_scatter.png),
velocity field with the 10% / 50% over-bulk-speed curves, centre-line
acceleration, packing fraction at the opening; and, when the run measured it
(/stress in run.h5), the slab stress sigma_yy against height with the Janssen fit.
"""
import os
import sys

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_stress(st, title, save):
    """sigma_yy (contact, kinetic, total) against height, with the Janssen fit
    averaged over the sampled free surfaces as in docs/hopper.md."""
    y = st["y"][:]
    yy = 4  # row-major xx,xy,xz,yx,yy,...
    contact = st["contact"][:][:, yy]
    kinetic = st["kinetic"][:][:, yy]
    at = dict(st.attrs)
    fig, ax = plt.subplots()
    ax.plot(contact, y, "o-", ms=3, label="contact")
    ax.plot(kinetic, y, "s-", ms=3, label="kinetic")
    ax.plot(contact + kinetic, y, "k-", label="total")
    surf = st["surface_y"][:]
    S, lam = at["janssen_S"], at["janssen_lambda"]
    if surf.size and np.isfinite(S) and np.isfinite(lam) and lam > 0:
        yf = y[y >= at["janssen_y_min"]]
        depth = surf[None, :] - yf[:, None]
        model = np.where(depth > 0, S * (1 - np.exp(-np.clip(depth, 0, None) / lam)), 0.0).mean(axis=1)
        state = "" if at["janssen_converged"] else " (not converged)"
        ax.plot(model, yf, "r--", label=f"Janssen S = {S:.3g} ± {at['janssen_S_err']:.2g}, "
                f"λ = {lam:.3g} ± {at['janssen_lambda_err']:.2g} d{state}")
    if np.isfinite(at["surface_mean"]):
        ax.axhline(at["surface_mean"], color="gray", ls=":", label="mean free surface")
    ax.set_xlabel("sigma_yy (m g / d^2, compressive positive)")
    ax.set_ylabel("y (d)")
    ax.set_title(f"slab stress ({int(at['samples'])} samples), " + title)
    ax.legend(fontsize="small")
    save(fig, "stress.png")


def draw_exit_scatter(ax, exit_group, g=1.0, title=""):
    """h = v^2/2g of every exit sample against x (run.h5 /exit/samples_x, samples_h),
    coloured by speed |v| = sqrt(2 g h), with the mean per bin (/exit/h) and its
    standard deviation (/exit/h_sd) as bars. Returns the scatter (for a colour bar),
    or None when the run recorded no samples (hopper.exit_samples = 0)."""
    if "samples_x" not in exit_group or exit_group["samples_x"].shape[0] == 0:
        ax.text(0.5, 0.5, "no exit samples recorded\n(hopper.exit_samples = 0 or no flow)", ha="center",
                va="center", transform=ax.transAxes)
        return None
    sx, sh = exit_group["samples_x"][:], exit_group["samples_h"][:]
    sc = ax.scatter(sx, sh, c=np.sqrt(2.0 * g * np.maximum(sh, 0.0)), s=2, alpha=0.35, cmap="plasma",
                    linewidths=0, rasterized=True)
    x, h = exit_group["x"][:], exit_group["h"][:]
    sd = exit_group["h_sd"][:] if "h_sd" in exit_group else None
    ax.errorbar(x, h, yerr=sd, fmt="o-", color="k", ms=3, lw=1, capsize=2, elinewidth=0.8,
                label="mean per %.3g d bin, bars: standard deviation" % (x[1] - x[0] if len(x) > 1 else 0))
    dropped = int(exit_group.attrs.get("samples_dropped", 0))
    note = " (%d more not kept: hopper.exit_samples)" % dropped if dropped else ""
    ax.set_xlabel("x - x_c (d)")
    ax.set_ylabel("h = v^2 / 2g (d)")
    ax.set_title("%s%s samples%s" % (title + ": " if title else "", format(len(sx), ","), note), fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    return sc


def main(out):
    path = os.path.join(out, "run.h5")
    if not os.path.exists(path):
        sys.exit(f"kdem plot: no run.h5 in {out}")
    plots = os.path.join(out, "plots")
    os.makedirs(plots, exist_ok=True)
    with h5py.File(path, "r") as f:
        par = dict(f["parameters"].attrs)
        a = par["opening"]
        orifice = par.get("orifice", "slot")
        circle = (orifice.decode() if isinstance(orifice, bytes) else str(orifice)) == "circle"
        title = f"{'D' if circle else 'a'} = {a:g}, mu_W = {par['mu_wall']:g}, seed {int(par['seed'])}"
        t = f["timeseries/t"][:]
        n = f["timeseries/N"][:]
        frac = f["timeseries/fill_fraction"][:]
        dndt = f["timeseries/dNdt"][:]
        flow = dict(f["flow"].attrs)
        written = []

        def save(fig, name):
            p = os.path.join(plots, name)
            fig.savefig(p, dpi=120, bbox_inches="tight")
            plt.close(fig)
            written.append(p)

        fig, ax = plt.subplots()
        ax.plot(t, 100 * frac, label="N(t)/N(0)")
        if flow["points"] >= 2 and n.size:
            tt = np.linspace(flow["t_begin"], flow["t_end"], 50)
            # the fit line: N = N(t_b) - W (t - t_b); anchor on the data mean in the window
            sel = (t >= flow["t_begin"]) & (t <= flow["t_end"])
            n_mean, t_mean = n[sel].mean(), t[sel].mean()
            ax.plot(tt, 100 * (n_mean - flow["rate"] * (tt - t_mean)) / n[0], "r--",
                    label=f"fit W = {flow['rate']:.4g} ± {flow['rate_err']:.2g} /tau ({flow['rate_g_per_s']:.3g} g/s)")
        ax.set_xlabel("t / tau")
        ax.set_ylabel("fill percentage")
        ax.set_title(title)
        ax.legend()
        save(fig, "fill.png")

        fig, ax = plt.subplots()
        ax.plot(t, dndt)
        ax.set_xlabel("t / tau")
        ax.set_ylabel("dN/dt (spheres / tau)")
        ax.set_title(title)
        save(fig, "dndt.png")

        fig, ax = plt.subplots()
        x = f["exit/x"][:]
        h = f["exit/h"][:]
        sd = f["exit/h_sd"][:] if "h_sd" in f["exit"] else None
        ax.errorbar(x, h, yerr=sd, fmt="o-", ms=3, capsize=2, elinewidth=0.8)
        ax.set_xlabel("r, distance from the orifice's axis (d)" if circle else "x - x_c (d)")
        ax.set_ylabel("h = v^2 / 2g (d)")
        ax.set_title("exit profile, " + title + (" (bars: standard deviation)" if sd is not None else ""))
        save(fig, "exit_profile.png")

        fig, ax = plt.subplots(figsize=(7, 4.5))
        g = abs(float(par.get("gravity_y", par.get("g", 1.0)))) or 1.0
        sc = draw_exit_scatter(ax, f["exit"], g, "exit samples, " + title)
        if sc is not None:
            fig.colorbar(sc, ax=ax, label="|v| (d / tau)")
        save(fig, "exit_scatter.png")

        cell = f["field"].attrs["cell"]
        speed = f["field/speed"][:]
        ny, nx = speed.shape
        fig, ax = plt.subplots(figsize=(8, 8 * ny / max(nx, 1) * 0.6 + 1))
        im = ax.imshow(speed, origin="lower", extent=[0, nx * cell, 0, ny * cell], aspect="equal", cmap="viridis")
        cx = f["field/curve_x"][:]
        fig.colorbar(im, ax=ax, label="|<v>| (d / tau)")
        if int(f["field"].attrs.get("band_in_pile", 1)):
            ax.plot(cx, f["field/curve10_y"][:], "w-", label="speed > 1.1 bulk")
            ax.plot(cx, f["field/curve50_y"][:], "r-", label="speed > 1.5 bulk")
            ax.legend(loc="upper right")
        else:
            ax.text(0.5, 0.97, "pile too low for the bulk band (1.5a..2.5a above the opening):\n"
                    "no bulk speed, no 10% / 50% curves", ha="center", va="top", fontsize=8,
                    transform=ax.transAxes, bbox=dict(facecolor="white", alpha=0.8, edgecolor="none"))
        ax.set_xlabel("x (d)")
        ax.set_ylabel("y (d)")
        ax.set_title("velocity field, " + title)
        save(fig, "velocity_field.png")

        fig, ax = plt.subplots()
        ax.plot(f["centreline/y"][:], f["centreline/ay"][:], "o-", ms=3)
        ax.axhline(-1.0, color="gray", ls=":", label="-g")
        ax.set_xlabel("y (d)")
        ax.set_ylabel("a_y = v_y dv_y/dy (g)")
        ax.set_title("centre-line acceleration, " + title)
        ax.legend()
        save(fig, "centreline_acceleration.png")

        fig, ax = plt.subplots()
        pt = f["packing/t"][:]
        phi = f["packing/phi"][:]
        ax.plot(pt, phi, "o-", ms=3)
        pk = dict(f["packing"].attrs)
        ax.axhline(pk["mean"], color="r", ls="--", label=f"mean {pk['mean']:.3f} ± {pk['std']:.3f}")
        ax.set_xlabel("t / tau")
        ax.set_ylabel("packing fraction at the opening")
        ax.set_title(title)
        ax.legend()
        save(fig, "packing_fraction.png")

        if "stress" in f:
            plot_stress(f["stress"], title, save)
    for p in written:
        print(p)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: kdem plot OUT")
    main(sys.argv[1])
