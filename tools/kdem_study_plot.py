#!/usr/bin/env python3
"""Figures of a `kdem study` output folder (called by kdem study; also by hand):

  python3 tools/kdem_study_plot.py OUT

reads OUT/study.h5 and, per replica, OUT/replicas/<name>/{replica.json, summary.json,
run.h5}, and writes into OUT (docs/paper-figures.md says which figure of the seed paper
each one answers):
  fill_a14.png            fill percentage 100 N(t)/N(0) against t at a = 14 (else the opening
                          nearest 14) for every series, one thin line per seed, with the
                          straight-line fit over each drain's steady window
  fill_mu0.png            the same for every opening at mu_W = 0 (else the lowest mu_W)
  dndt.png                dN/dt against t, one panel per series, one line per opening
                          (mean over seeds, with a running mean over 1 tau)
  flow_rate.png           W (spheres/tau) against a - d on log-log axes, power-law fit per
                          series (solid) and Beverloo fit (dashed)
  flow_rate_gs.png        W in g/s against a - d on log-log axes, pooled-error bars,
                          power law with gamma +- its error per series
  packing.png             packing fraction at the opening against a, standard deviation
                          over time (pooled over seeds) as bars, B (1 - C exp(-a/L)) with L
  packing_boxes.png       both packing boxes against a, one panel per series: the opening box
                          (-d/2 <= y < d/2) and the box on the base's top (d/2 <= y < 3d/2),
                          pooled errors as bars, each box's B (1 - C exp(-a/L))
  exit_speed.png          the mean speed of the spheres in the opening box against a, over the
                          whole opening (left) and within d/2 of its centre line (right)
  exit_profiles.png       h = v^2/2g against x for every opening (one panel per series), with
                          the seed-to-seed standard deviation as bars
  exit_collapse.png       the same against x/a (left) and h/a against x/a (right), with the
                          parabola and A (1 - B exp(-C (|X| - 1))) fits, every series
  collapse.png            mu_W = 0 in x/a, h/a and the highest mu_W in x/a, h, with both fits
  exit_scatter.png        one run (a = 14, mu_W = 0.3, lowest seed; else the nearest): h of
                          every sphere in the opening box at every flow sample against x,
                          coloured by speed, with the mean and standard deviation per bin
                          (KDEM_SCATTER_OPENING, KDEM_SCATTER_MU_WALL choose another run)
  velocity_fields.png     time- and seed-averaged speed maps for a = 14 and 22 (else the two
                          largest openings) at every series, colour bar, 10% / 50% curves
  velocity_deviation.png  arrows of the velocity minus the mean flow of its height (row),
                          lower half of the measured pile, two openings, every series
  centreline.png          a_y = v_y dv_y/dy along the centre line against y
  centreline_methods.png  a_y along the centre line both ways (v_y dv_y/dy of the cell means,
                          and the tracked spheres' finite differences of positions,
                          hopper.track_every apart) at the opening nearest 14 and the largest
  stress.png              sigma_yy during the drain against height (when the runs measured it)
A figure that cannot be made from what the study holds (one opening, no mu_W = 0 series,
no stress, a failed replica, ...) is skipped with the reason on stderr; the others are
still written. Needs python3-matplotlib, python3-h5py and python3-numpy (Debian packages).
"""
import glob
import json
import math
import os
import sys
import traceback

try:
    import h5py
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    import numpy as np
except ImportError as e:  # pragma: no cover
    sys.exit("kdem_study_plot.py needs python3-matplotlib, python3-h5py and python3-numpy: %s" % e)

# The seed paper's spheres (scenes' [physical] defaults): steel, d = 2.5 mm.
SPHERE_DIAMETER_M = 2.5e-3
SPHERE_DENSITY_G_CM3 = 7.8
GRAVITY_M_S2 = 9.81
RUNNING_MEAN_TAU = 1.0  # dndt.png: width of the running mean drawn over the raw dN/dt


class Skip(Exception):
    """A figure that this study's outputs cannot make; the message says why."""


# ---------------------------------------------------------------- units


def sphere_mass_g(diameter_m=SPHERE_DIAMETER_M, density_g_cm3=SPHERE_DENSITY_G_CM3):
    """m = rho pi d^3 / 6 in grams (d in cm)."""
    d_cm = diameter_m * 100.0
    return density_g_cm3 * math.pi * d_cm ** 3 / 6.0


def tau_seconds(diameter_m=SPHERE_DIAMETER_M, g_m_s2=GRAVITY_M_S2):
    """The reduced time unit tau = sqrt(d / g) in seconds."""
    return math.sqrt(diameter_m / g_m_s2)


def grams_per_second(w, diameter_m=SPHERE_DIAMETER_M, density_g_cm3=SPHERE_DENSITY_G_CM3,
                     g_m_s2=GRAVITY_M_S2):
    """A flow rate in spheres/tau (reduced units d = m = 1, tau = sqrt(d/g)) in g/s:
    W m_sphere[g] / tau[s]. With the defaults m = 0.06381 g, tau = 0.01596 s: 1 sphere/tau = 3.997 g/s."""
    return np.asarray(w, dtype=float) * sphere_mass_g(diameter_m, density_g_cm3) / tau_seconds(diameter_m, g_m_s2)


# ---------------------------------------------------------------- reading


def text(value):
    """HDF5 string attributes come back as bytes from some h5py versions."""
    return value.decode() if isinstance(value, bytes) else str(value)


def fit_params(group):
    return {k: float(group.attrs[k]) for k in group.attrs if not k.endswith("_err")
            and k not in ("chi2", "dof", "points", "converged", "note")}


def converged(group):
    return int(group.attrs.get("converged", 0)) == 1 and len(fit_params(group)) > 0


def fit_note(group, width=48):
    """Why a fit has no numbers (fits.md's note), shortened for a legend."""
    note = text(group.attrs.get("note", "")) or "not converged"
    note = note.replace("not fitted: ", "").split(": ", 1)[-1]
    return note if len(note) <= width else note[:width - 3] + "..."


def series_name(s):
    """'mu_wall=0.3, depth=2' -> 'mu_W = 0.3, depth=2'."""
    return text(s.attrs["label"]).replace("mu_wall=", "mu_W = ")


def unquote(v):
    return v[1:-1] if len(v) >= 2 and v[0] == '"' else v


def settings_label(settings):
    """The series label kdem gives a replica's settings (all axes but seed and opening)."""
    parts = ["%s=%s" % (k.rsplit(".", 1)[-1], unquote(v)) for k, v in settings.items()
             if k not in ("run.seed", "hopper.opening")]
    return ", ".join(parts) or "all"


class Replica:
    """One analysed replica: where its outputs are and what it ran; run.h5 read on demand."""

    def __init__(self, folder, record, opening, mu_wall, seed):
        self.folder, self.name = folder, record.get("name", os.path.basename(folder))
        self.label = settings_label(record.get("settings", {}))
        self.opening, self.mu_wall, self.seed = opening, mu_wall, seed
        self._run = None

    def run(self):
        """The datasets the figures use, as numpy arrays (None where run.h5 lacks them)."""
        if self._run is None:
            try:
                self._run = read_run(self.folder)
            except (OSError, KeyError, ValueError) as e:  # a damaged run.h5 leaves this replica out
                note("%s/run.h5 unreadable (%s): left out of the per-replica figures" % (self.folder, e))
                self._run = read_run(None)
        return self._run


def read_run(folder):
    """run.h5 and summary.json of a replica folder; folder None: a run with no data."""
    if folder is None:
        return dict(t=None, N=None, fill=None, phi=None, vx=None, vy=None, count=None, flow={}, par={},
                    field={}, surface=np.nan, summary={})
    with h5py.File(os.path.join(folder, "run.h5"), "r") as f:
        def get(name):
            return f[name][()] if name in f else None
        r = {k: get(v) for k, v in (("t", "/timeseries/t"), ("N", "/timeseries/N"),
                                    ("fill", "/timeseries/fill_fraction"), ("phi", "/packing/phi"),
                                    ("vx", "/field/vx"), ("vy", "/field/vy"), ("count", "/field/count"))}
        r["flow"] = dict(f["/flow"].attrs) if "/flow" in f else {}
        r["par"] = dict(f["/parameters"].attrs) if "/parameters" in f else {}
        r["field"] = dict(f["/field"].attrs) if "/field" in f else {}
        r["surface"] = float(f["/stress"].attrs.get("surface_mean", np.nan)) if "/stress" in f else np.nan
    try:
        with open(os.path.join(folder, "summary.json")) as s:
            r["summary"] = json.load(s)
    except (OSError, ValueError):
        r["summary"] = {}
    return r


def folder_safe(key):
    """study.h5's /replicas/axis_<key> name of a sweep key (kdem's folder_safe)."""
    return "".join(c if c.isalnum() or c in ".-_" else "_" for c in key)


def replica_records(out):
    """Every OUT/replicas/*/replica.json as (folder, record); unreadable ones are named."""
    found = []
    for path in sorted(glob.glob(os.path.join(out, "replicas", "*", "replica.json"))):
        try:
            with open(path) as j:
                found.append((os.path.dirname(path), json.load(j)))
        except (OSError, ValueError) as e:
            note("%s unreadable (%s)" % (path, e))
    return found


def row_of(rec, axes, analysed):
    """The study.h5 /replicas row of a replica record: the row whose numeric sweep axes
    (axis_* datasets) equal the record's settings; among several (a non-numeric axis), or
    without axis datasets, the record's index. None when the study no longer has it."""
    rows = list(range(len(analysed)))
    for key, value in rec.get("settings", {}).items():
        col = axes.get(folder_safe(key))
        if col is None:
            continue
        try:
            v = float(unquote(value))
        except ValueError:
            continue
        rows = [k for k in rows if col[k] == v]
    index = rec.get("index")
    if len(rows) == 1 and (axes or index == rows[0]):
        return rows[0]
    return index if index in rows else None


def load_replicas(out, f):
    """The analysed replicas (study.h5 /replicas analysed = 1) whose folder holds a run.h5,
    matched to their study.h5 row by their settings; the others are named on stderr."""
    rows = f["/replicas"]
    analysed = rows["analysed"][()]
    axes = {k[len("axis_"):]: rows[k][()] for k in rows.keys() if k.startswith("axis_")}
    by_row = {}
    for folder, rec in replica_records(out):
        k = row_of(rec, axes, analysed)
        if k is not None and analysed[k] == 1:
            by_row[k] = (folder, rec)
    reps = []
    for k in range(len(analysed)):
        if analysed[k] != 1:
            continue
        folder, rec = by_row.get(k, (None, None))
        if folder is None or not os.path.exists(os.path.join(folder, "run.h5")):
            note("replica %d is analysed in study.h5 but %s: left out of the per-replica figures"
                 % (k, "no readable replica.json under %s/replicas matches it" % out if folder is None
                    else "%s has no run.h5" % folder))
            continue
        reps.append(Replica(folder, rec, float(rows["opening"][k]), float(rows["mu_wall"][k]),
                            int(rows["seed"][k])))
    return reps


def note(msg):
    print("kdem_study_plot: " + msg, file=sys.stderr)


# ---------------------------------------------------------------- the study


class Study:
    """study.h5's series and the replicas behind each."""

    def __init__(self, out, f):
        self.out = out
        n = int(f["/series"].attrs["count"])
        self.series = [f["/series/%d" % i] for i in range(n)]
        self.replicas = load_replicas(out, f) if "/replicas" in f else []

    def runs_of(self, s, opening=None):
        """The replicas of series s (at one opening), by label, else by mu_W when that is unique."""
        label = text(s.attrs["label"])
        mine = [r for r in self.replicas if r.label == label]
        if not mine and sum(float(t.attrs["mu_wall"]) == float(s.attrs["mu_wall"]) for t in self.series) == 1:
            mine = [r for r in self.replicas if r.mu_wall == float(s.attrs["mu_wall"])]
        return [r for r in mine if opening is None or r.opening == opening]

    def openings(self):
        return sorted({float(a) for s in self.series for a in s["opening"][()]})

    def opening_colour(self, a):
        """One colour per opening in every figure that draws a line per opening."""
        openings = self.openings()
        return colours()[openings.index(float(a)) % 10] if float(a) in openings else "k"

    def physical(self):
        """[physical] of the first replica's run.h5, else the seed paper's defaults."""
        par = self.replicas[0].run()["par"] if self.replicas else {}
        return dict(diameter_m=float(par.get("physical_diameter_m", SPHERE_DIAMETER_M)),
                    density_g_cm3=float(par.get("physical_density_g_cm3", SPHERE_DENSITY_G_CM3)),
                    g_m_s2=float(par.get("physical_g_m_s2", GRAVITY_M_S2)))


def lowest_mu_series(series):
    """The mu_W = 0 series (else those of the lowest mu_W) and a word on which it is."""
    if not series:
        raise Skip("no series in study.h5")
    mus = [float(s.attrs["mu_wall"]) for s in series]
    low = min(mus)
    return [s for s, m in zip(series, mus) if m == low], ("" if low == 0 else " (no mu_W = 0 series: lowest)")


def highest_mu_series(series):
    mus = [float(s.attrs["mu_wall"]) for s in series]
    return series[int(np.argmax(mus))]


def nearest(values, target, exclude=()):
    pool = [v for v in values if v not in exclude] or list(values)
    return min(pool, key=lambda v: (abs(v - target), v))


def opening_word(a, target):
    return "a = %g" % a if a == target else "a = %g (%g not swept: nearest)" % (a, target)


def colours():
    return plt.rcParams["axes.prop_cycle"].by_key()["color"]


def save(fig, out, name):
    path = os.path.join(out, name)
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    os.replace(tmp, path)
    plt.close(fig)


def panel_grid(n, w=4.6, h=3.6, max_cols=4):
    """A figure with n panels in rows of at most max_cols; unused panels hidden."""
    cols = max(1, min(n, max_cols))
    rows = max(1, -(-n // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(w * cols, h * rows), squeeze=False, constrained_layout=True)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def outside_legend(ax, **kw):
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **kw)


# ---------------------------------------------------------------- fill percentage and dN/dt


def steady_fit_line(run):
    """The flow-rate fit over the steady window as (t, 100 N_fit/N0), or None: the
    least-squares line W = -slope passes through the mean of the window's samples,
    which are selected as kdem selects them (in_steady_window, include/kdem/analysis.hpp)."""
    t, n, flow, par = run["t"], run["N"], run["flow"], run["par"]
    n0 = float(run["summary"].get("particles_initial") or (n[0] if n is not None and len(n) else 0))
    if t is None or n is None or n0 <= 0 or int(flow.get("points", 0)) < 2:
        return None
    frac = n / n0
    after = float(par.get("steady_after", 0.0))
    sel = (frac >= float(par.get("steady_to", 0.25))) & (
        (frac <= float(par.get("steady_from", 0.85))) | ((after > 0) & (t >= after)))
    if sel.sum() < 2:
        return None
    tt = np.array([float(flow["t_begin"]), float(flow["t_end"])])
    return tt, 100.0 * (n[sel].mean() - float(flow["rate"]) * (tt - t[sel].mean())) / n0


def draw_fill(ax, runs, colour, label):
    """Each seed's fill percentage (thin line) and its steady-window fit (black dashed)."""
    for r in runs:
        run = r.run()
        if run["t"] is None or run["fill"] is None:
            continue
        ax.plot(run["t"], 100.0 * run["fill"], "-", lw=0.8, color=colour, label=label)
        label = None  # one legend entry per group of seeds
        line = steady_fit_line(run)
        if line is not None:
            ax.plot(line[0], line[1], "k--", lw=1.2)


def rate_word(s, a, runs):
    """'W = m ± e' at opening a: the mean over seeds and its pooled error (study.h5), or
    with one seed the replica's batch-means error."""
    i = list(s["opening"][()]).index(a)
    w, err, n = float(s["flow_rate"][i]), float(point_errors(s)[i]), int(s["seeds"][i])
    if not w > 0:
        return "no W (the drain never reached its steady window)"
    if n > 1:
        return "W = %.3g ± %.2g (%s, %d seeds)" % (w, err, "pooled" if "flow_rate_err" in s else "SEM", n)
    err = float(runs[0].run()["flow"].get("rate_err", np.nan)) if runs else np.nan
    return "W = %.3g ± %.2g (batch means, 1 seed)" % (w, err)


def fill_axes(ax, title):
    ax.plot([], [], "k--", lw=1.2, label="line fit over the steady window")
    ax.set_xlabel("time since the drain started, t (tau)")
    ax.set_ylabel("fill percentage 100 N(t) / N(0) (%)")
    ax.set_title(title, fontsize=9)
    outside_legend(ax)


def fill_a14(st):
    openings = st.openings()
    if not openings:
        raise Skip("no openings in study.h5")
    a = nearest(openings, 14.0)
    fig, ax = plt.subplots(figsize=(10, 4.8), constrained_layout=True)
    drawn = 0
    for i, s in enumerate(st.series):
        runs = st.runs_of(s, a)
        if not runs or a not in list(s["opening"][()]):
            continue
        draw_fill(ax, runs, colours()[i % 10], "%s: %s" % (series_name(s), rate_word(s, a, runs)))
        drawn += 1
    if not drawn:
        raise Skip("no replica with run.h5 at a = %g" % a)
    fill_axes(ax, "Fill percentage, %s, every series (one thin line per seed)\nW in spheres/tau"
              % opening_word(a, 14.0))
    save(fig, st.out, "fill_a14.png")


def fill_mu0(st):
    chosen, why = lowest_mu_series(st.series)
    fig, axes = panel_grid(len(chosen), 10, 4.8, max_cols=1)
    drawn = 0
    for ax, s in zip(axes, chosen):
        for a in s["opening"][()]:
            runs = st.runs_of(s, float(a))
            if runs:
                draw_fill(ax, runs, st.opening_colour(a),
                          "a = %g: %s" % (a, rate_word(s, float(a), runs)))
                drawn += 1
        fill_axes(ax, "Fill percentage, %s%s, every opening (one thin line per seed)\nW in spheres/tau"
                  % (series_name(s), why))
    if not drawn:
        plt.close(fig)
        raise Skip("no replica with run.h5 in the series %s" % series_name(chosen[0]))
    save(fig, st.out, "fill_mu0.png")


def seed_mean_dndt(runs):
    """(t, dN/dt) with dN/dt = (N[i+1] - N[i-1]) / 2 per sample interval, divided by the
    interval to give spheres/tau, averaged over the seeds while all of them still drain
    (the seeds sample N at the same times). None without two samples."""
    series = []
    for r in runs:
        t, n = r.run()["t"], r.run()["N"]
        if t is not None and n is not None and len(t) >= 3:
            series.append((t, n))
    if not series:
        return None
    m = min(len(t) for t, _ in series)
    dt = float(series[0][0][1] - series[0][0][0])
    same = all(np.allclose(t[:m], series[0][0][:m]) for t, _ in series)
    use = series if same else series[:1]
    d = np.mean([(n[2:m] - n[:m - 2]) / 2.0 / dt for _, n in use], axis=0)
    return series[0][0][1:m - 1], d, dt, len(use)


def running_mean(y, k):
    """The centred mean over k samples (fewer at the ends, so the ends are not pulled to 0)."""
    if k <= 1 or len(y) < k:
        return y
    box = np.ones(k)
    return np.convolve(y, box, mode="same") / np.convolve(np.ones(len(y)), box, mode="same")


def draw_dndt_panel(ax, st, s, openings):
    """One series: per opening the raw seed-mean dN/dt (faint), its running mean and -W."""
    drawn, seeds = [], set()
    for j, a in enumerate(s["opening"][()]):
        got = seed_mean_dndt(st.runs_of(s, float(a)))
        if got is None:
            continue
        t, d, dt, nseeds = got
        c = st.opening_colour(a)
        ax.plot(t, d, "-", lw=0.4, alpha=0.35, color=c)
        ax.plot(t, running_mean(d, max(1, int(round(RUNNING_MEAN_TAU / dt)))), "-", lw=1.3, color=c)
        if float(s["flow_rate"][j]) > 0:  # 0: no steady window, no fit
            ax.axhline(-float(s["flow_rate"][j]), color=c, ls=":", lw=1)
        drawn.append(dt)
        seeds.add(nseeds)
    ax.set_xlabel("time since the drain started, t (tau)")
    ax.set_ylabel("dN/dt (spheres / tau)")
    ax.set_title("%s (mean over %s seed(s))" % (series_name(s), "/".join(str(n) for n in sorted(seeds)) or "no"),
                 fontsize=9)
    return drawn


def dndt_legend(fig, openings, dt):
    handles = [matplotlib.lines.Line2D([], [], color=colours()[k % 10], lw=1.3, label="a = %g" % a)
               for k, a in enumerate(openings)]
    handles += [matplotlib.lines.Line2D([], [], color="k", lw=0.4, alpha=0.5,
                                        label="raw (sample interval %.3g tau)" % dt),
                matplotlib.lines.Line2D([], [], color="k", lw=1.3, label="running mean over %g tau" % RUNNING_MEAN_TAU),
                matplotlib.lines.Line2D([], [], color="k", ls=":", lw=1, label="-W (steady-window fit)")]
    fig.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 0.93))


def dndt(st):
    if not st.series:
        raise Skip("no series in study.h5")
    openings = st.openings()
    fig, axes = panel_grid(len(st.series), 5.0, 3.8, max_cols=2)
    drawn = [dt for ax, s in zip(axes, st.series) for dt in draw_dndt_panel(ax, st, s, openings)]
    if not drawn:
        plt.close(fig)
        raise Skip("no replica run.h5 with an N(t) series")
    dndt_legend(fig, openings, drawn[0])
    fig.suptitle("dN/dt = (N[i+1] - N[i-1]) / 2 per sample interval, divided by the interval: spheres / tau",
                 fontsize=10)
    save(fig, st.out, "dndt.png")


# ---------------------------------------------------------------- flow rate and packing


def gamma_word(g):
    """'gamma = x ± y' of a power-law fit group, or why it has none."""
    if converged(g):
        return "gamma = %.3g ± %.2g" % (fit_params(g)["gamma"], float(g.attrs["gamma_err"]))
    return "no power law (%s)" % fit_note(g)


def plain_log_axes(ax):
    """Log-log axes labelled 3, 10, 20 rather than 3 x 10^0; an axis spanning less than a
    decade gets evenly spaced round ticks (a log locator would leave most of it bare)."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain = matplotlib.ticker.FuncFormatter(lambda v, _: "%g" % v)
    for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
        axis.set_major_formatter(plain)
        if lim[0] > 0 and math.log10(lim[1] / lim[0]) < 1.0:
            axis.set_major_locator(matplotlib.ticker.MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        else:
            axis.set_minor_formatter(matplotlib.ticker.LogFormatter(labelOnlyBase=False, minor_thresholds=(2, 1.0)))


def point_errors(s):
    """The per-opening errors the fits were weighted with: the pooled model's
    (flow_rate_err, docs/study-fits.md) or, in an older study.h5, the SEM."""
    return s["flow_rate_err"][()] if "flow_rate_err" in s else s["flow_rate_sem"][()]


def measured_rates(s):
    """(a - d, W, error) of the series' openings with a measured flow rate (W > 0; a
    drain that never reached its steady window has W = 0 in study.h5)."""
    d = float(s.attrs["diameter"])
    w, sem = s["flow_rate"][()], point_errors(s)
    ok = w > 0
    return s["opening"][()][ok] - d, w[ok], sem[ok]


def require_rates(series):
    if not any(len(measured_rates(s)[0]) for s in series):
        raise Skip("no opening of any series has a measured flow rate (no steady window)")


def draw_rates(ax, s, c, factor, label):
    """The series' W (times factor) with its point errors as bars and, when fitted, its power law."""
    x, w, sem = measured_rates(s)
    ax.errorbar(x, factor * w, yerr=factor * sem, fmt="o", color=c, capsize=2, label=label)
    if converged(s["power_law"]) and len(x):
        p = fit_params(s["power_law"])
        xs = np.geomspace(max(x.min() * 0.9, 1e-3), x.max() * 1.1, 100)
        ax.plot(xs, factor * p["C"] * xs ** p["gamma"], "-", color=c)
    return x


def flow_rate(st):
    require_rates(st.series)
    fig, ax = plt.subplots(figsize=(10, 4.8), constrained_layout=True)
    for i, s in enumerate(st.series):
        c = colours()[i % 10]
        x = draw_rates(ax, s, c, 1.0, "%s: %s" % (series_name(s), gamma_word(s["power_law"])))
        if converged(s["beverloo"]) and len(x):
            p, d = fit_params(s["beverloo"]), float(s.attrs["diameter"])
            aa = np.geomspace(max(x.min() * 0.9, 1e-3), x.max() * 1.1, 100) + d
            ok = aa - p["k"] * d > 0
            ax.plot(aa[ok] - d, p["W0"] * (aa[ok] - p["k"] * d) ** 1.5, "--", color=c, lw=0.8)
    plain_log_axes(ax)
    ax.set_xlabel("a - d (d)")
    ax.set_ylabel("W (spheres / tau)")
    ax.set_title("Flow rate: power law (solid), Beverloo (dashed); bars: the pooled errors of the seed means",
                 fontsize=9)
    outside_legend(ax)
    save(fig, st.out, "flow_rate.png")


def flow_rate_gs(st):
    require_rates(st.series)
    phys = st.physical()
    factor = float(grams_per_second(1.0, **phys))
    fig, ax = plt.subplots(figsize=(10, 4.8), constrained_layout=True)
    for i, s in enumerate(st.series):
        n = int(np.min(s["seeds"][()])) if len(s["seeds"]) else 0
        draw_rates(ax, s, colours()[i % 10], factor, "%s (%d seed%s): %s" % (
            series_name(s), n, "s"[:n > 1], gamma_word(s["power_law"])))
    plain_log_axes(ax)
    ax.set_xlabel("a - d (sphere diameters; d = %g mm)" % (phys["diameter_m"] * 1e3))
    ax.set_ylabel("mass flow rate W (g / s)")
    ax.set_title("W = C (a - d)^gamma; bars: pooled errors of the seed means\n1 sphere/tau = %.4g g/s (steel, "
                 "rho = %g g/cm^3, g = %g m/s^2)" % (factor, phys["density_g_cm3"], phys["g_m_s2"]), fontsize=9)
    outside_legend(ax)
    save(fig, st.out, "flow_rate_gs.png")


def packing_time_sd(st, s, a):
    """The standard deviation over time of the packing samples (steady window) of every
    seed at opening a, pooled (all samples together); NaN without samples."""
    phis = [r.run()["phi"] for r in st.runs_of(s, a)]
    phis = [p for p in phis if p is not None and len(p)]
    pooled = np.concatenate(phis) if phis else np.array([])
    return float(np.std(pooled, ddof=1)) if len(pooled) > 1 else np.nan


def dodge(st, i):
    """A small sideways offset of series i (1% of the opening range per series), so that
    the bars of series at one opening do not hide each other."""
    openings = st.openings()
    span = (openings[-1] - openings[0]) or 1.0
    return (i - (len(st.series) - 1) / 2.0) * 0.01 * span


def packing(st):
    if not any(np.isfinite(s["packing_fraction"][()]).any() for s in st.series):
        raise Skip("no packing fraction in study.h5 (hopper.packing_every = 0?)")
    fig, ax = plt.subplots(figsize=(10, 4.8), constrained_layout=True)
    for i, s in enumerate(st.series):
        c = colours()[i % 10]
        a = s["opening"][()]
        sd = np.array([packing_time_sd(st, s, float(x)) for x in a])
        g = s["packing_fit"]
        word = "L = %.3g ± %.2g d" % (fit_params(g)["L"], float(g.attrs["L_err"])) if converged(g) else \
            "no fit (%s)" % fit_note(g)
        ax.errorbar(a + dodge(st, i), s["packing_fraction"][()], yerr=np.nan_to_num(sd), fmt="o", color=c,
                    capsize=2, label="%s: %s" % (series_name(s), word))
        janda_line(ax, g, a, "-", c)
    ax.set_xlabel("opening a (d)")
    ax.set_ylabel("packing fraction at the opening")
    ax.set_title("Packing fraction (mean over seeds of each drain's time mean); line: B (1 - C exp(-a/L))\n"
                 "bars: standard deviation over time, steady window, all seeds pooled;\n"
                 "series offset sideways by 1% of the opening range", fontsize=9)
    outside_legend(ax)
    save(fig, st.out, "packing.png")


def janda_line(ax, g, a, style, colour):
    if converged(g):
        p = fit_params(g)
        xs = np.linspace(a.min(), a.max(), 100)
        ax.plot(xs, p["B"] * (1 - p["C"] * np.exp(-xs / p["L"])), style, color=colour)


def janda_word(g):
    return "L = %.3g ± %.2g" % (fit_params(g)["L"], float(g.attrs["L_err"])) if converged(g) else "no fit"


def packing_boxes(st):
    if not any("packing_fraction_above" in s and np.isfinite(s["packing_fraction_above"][()]).any()
               for s in st.series):
        raise Skip("no packing fraction above the base in study.h5 (runs of a kdem before 2026-12-24?)")
    fig, axes = plt.subplots(1, len(st.series), figsize=(3.6 * len(st.series), 4), squeeze=False,
                             constrained_layout=True, sharey=True)
    for ax, s in zip(axes[0], st.series):
        a = s["opening"][()]
        for key, fit, colour, name in (("packing_fraction", "packing_fit", "C0", "-d/2 <= y < d/2"),
                                       ("packing_fraction_above", "packing_above_fit", "C3", "d/2 <= y < 3d/2")):
            err = s[key + "_err"][()] if key + "_err" in s else s[key + "_sem"][()]
            ax.errorbar(a, s[key][()], yerr=np.nan_to_num(err), fmt="o", color=colour, capsize=2,
                        label="%s: %s" % (name, janda_word(s[fit])))
            janda_line(ax, s[fit], a, "-", colour)
        ax.set_title(series_name(s), fontsize=9)
        ax.set_xlabel("opening a (d)")
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel("packing fraction in a box a wide, d high")
    fig.suptitle("Packing at the opening: level with the base spheres, and on the base's top "
                 "(mean over seeds ± pooled error)", fontsize=9)
    save(fig, st.out, "packing_boxes.png")


def exit_speed(st):
    if not any("exit_speed" in s and np.isfinite(s["exit_speed"][()]).any() for s in st.series):
        raise Skip("no exit speed in study.h5 (runs of a kdem before 2026-12-24?)")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True, sharey=True)
    for i, s in enumerate(st.series):
        c = colours()[i % 10]
        a = s["opening"][()]
        for ax, key in zip(axes, ("exit_speed", "exit_speed_centre")):
            ax.errorbar(a + dodge(st, i), s[key][()], yerr=np.nan_to_num(s[key + "_err"][()]), fmt="o-",
                        color=c, capsize=2, label=series_name(s))
    axes[0].set_title("mean |v| over the opening box", fontsize=9)
    axes[1].set_title("mean |v| within d/2 of the centre line", fontsize=9)
    for ax in axes:
        ax.set_xlabel("opening a (d)")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("exit speed (d / tau)")
    axes[1].legend(fontsize=8)
    save(fig, st.out, "exit_speed.png")


# ---------------------------------------------------------------- exit profiles


def any_finite(st, key):
    """Whether some point of some series holds a finite value of dataset `key`."""
    return any(key in s["points"][k] and np.isfinite(s["points"][k][key][()]).any()
               for s in st.series for k in s["points"].keys())


def per_opening_panels(st, xkey, ykey, xlabel, ylabel, name, errkey=None, title=""):
    """One panel per series, one line per opening (exit profiles, centre line, stress);
    with errkey, error bars from that dataset."""
    if not any_finite(st, ykey):
        raise Skip("no point holds a value of %s (the runs did not measure it: hopper.field_every = 0?)" % ykey)
    fig, axes = panel_grid(len(st.series))
    for ax, s in zip(axes, st.series):
        pts = s["points"]
        for k in sorted(pts.keys(), key=int):
            p = pts[k]
            if xkey not in p or ykey not in p or not np.isfinite(p[ykey][()]).any():
                continue  # not measured, or no steady window in any seed
            lab, c = "a = %g" % p.attrs["opening"], st.opening_colour(p.attrs["opening"])
            if errkey and errkey in p:
                ax.errorbar(p[xkey][()], p[ykey][()], yerr=np.nan_to_num(p[errkey][()]), fmt="-", capsize=1.5,
                            elinewidth=0.6, color=c, label=lab)
            else:
                ax.plot(p[xkey][()], p[ykey][()], "-", color=c, label=lab)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(series_name(s) + title, fontsize=9)
        ax.legend(fontsize=6)
    save(fig, st.out, name)


def exit_profiles(st):
    n = min((int(np.min(s["seeds"][()])) for s in st.series if len(s["seeds"])), default=0)
    bars = ", bars: SD over seeds" if n > 1 else ", 1 seed: no bars"
    circle = any(is_orifice(s) for s in st.series)
    xlabel = "r, distance from the orifice's axis (d)" if circle else "x from the opening centre (d)"
    per_opening_panels(st, "exit_x", "exit_h", xlabel, "h = v^2 / 2g (d)", "exit_profiles.png", errkey="exit_h_sd",
                       title=bars)


def collapse_openings(s):
    """The openings behind collapse_*/opening_index: the series' points with an exit profile."""
    pts = s["points"]
    return [float(pts[k].attrs["opening"]) for k in sorted(pts.keys(), key=int)
            if "exit_h" in pts[k] and np.isfinite(pts[k]["exit_h"][()]).any()]


def draw_collapse(ax, st, s, name):
    g = s[name]
    X, H = g["X"][()], g["H"][()]
    if not len(X):
        ax.text(0.5, 0.5, "no exit profiles", ha="center", transform=ax.transAxes)
        return
    idx, opens = g["opening_index"][()].astype(int), collapse_openings(s)
    for o in np.unique(idx):
        m = idx == o
        known = o < len(opens)
        ax.plot(X[m], H[m], ".", ms=3, color=st.opening_colour(opens[o]) if known else "grey",
                label="a = %g" % opens[o] if known else None)
    xs = np.linspace(X.min(), X.max(), 200)
    if converged(g["parabola"]):
        p = fit_params(g["parabola"])
        ax.plot(xs, p["p0"] + p["p1"] * xs + p["p2"] * xs ** 2, "k-", lw=1, label="parabola")
    if converged(g["exponential"]):
        p = fit_params(g["exponential"])
        ax.plot(xs, p["A"] * (1 - p["B"] * np.exp(-p["C"] * (np.abs(xs) - 1))), "r--", lw=1,
                label="A (1 - B exp(-C (|x/a| - 1)))")
    ax.legend(fontsize=6)


def is_orifice(s):
    """Whether series s drains through a circular orifice (its exit x is the radius r, its a the diameter D)."""
    return text(s.attrs.get("orifice", "slot")) == "circle"


def collapse_labels(ax, s, name):
    scaled_h = name == "collapse_xh"
    x, a = ("r", "D") if is_orifice(s) else ("x", "a")
    ax.set_xlabel("%s / %s" % (x, a))
    ax.set_ylabel("h / %s" % a if scaled_h else "h = v^2 / 2g (d)")
    ax.set_title("%s, %s, quality %.3g" % (series_name(s), "%s/%s and h/%s" % (x, a, a) if scaled_h else
                                           "%s/%s only" % (x, a), float(s[name].attrs["quality"])), fontsize=8)


def require_collapse(series):
    if not any(len(s[name]["X"]) for s in series for name in ("collapse_x", "collapse_xh")):
        raise Skip("no exit profiles to collapse (hopper.field_every = 0?)")


def exit_collapse(st):
    require_collapse(st.series)
    fig, axes = panel_grid(2 * len(st.series), 4.6, 3.4, max_cols=2)
    for i, s in enumerate(st.series):
        for j, name in enumerate(("collapse_x", "collapse_xh")):
            draw_collapse(axes[2 * i + j], st, s, name)
            collapse_labels(axes[2 * i + j], s, name)
    save(fig, st.out, "exit_collapse.png")


def collapse(st):
    low, why = lowest_mu_series(st.series)
    high = highest_mu_series(st.series)
    require_collapse([low[0], high])
    fig, axes = panel_grid(2, 5.2, 3.9, max_cols=2)
    for ax, s, name in ((axes[0], low[0], "collapse_xh"), (axes[1], high, "collapse_x")):
        draw_collapse(ax, st, s, name)
        collapse_labels(ax, s, name)
    axes[0].set_title(axes[0].get_title() + why, fontsize=8)
    save(fig, st.out, "collapse.png")


# ---------------------------------------------------------------- velocity fields


def field_openings(openings):
    """The openings drawn in velocity_fields.png: 14 and 22 when swept, else the two largest."""
    pick = [a for a in (14.0, 22.0) if a in openings]
    return pick if len(pick) == 2 else openings[-2:]


def velocity_fields(st):
    """Seed-averaged speed maps, one row per series (every mu_W), one column per chosen
    opening, with a colour bar and the 10% / 50% curves; where the pile was too low
    for the bulk band the panel says so instead of drawing curves."""
    series = st.series
    openings = field_openings(st.openings())
    if not series or not openings:
        raise Skip("no series or openings in study.h5")
    if not any_finite(st, "field_speed"):
        raise Skip("no velocity field in study.h5 (hopper.field_every = 0?)")
    fig, axes = plt.subplots(len(series), len(openings), figsize=(4.6 * len(openings), 3.6 * len(series)),
                             squeeze=False, constrained_layout=True)
    for i, s in enumerate(series):
        by_a = {float(s["points"][k].attrs["opening"]): s["points"][k] for k in s["points"].keys()}
        for j, a in enumerate(openings):
            speed_panel(fig, axes[i][j], s, a, by_a.get(a))
    save(fig, st.out, "velocity_fields.png")


def speed_panel(fig, ax, s, a, p):
    ax.set_title("%s, a = %g" % (series_name(s), a), fontsize=8)
    if p is None or "field_speed" not in p:
        ax.text(0.5, 0.5, "not run", ha="center", transform=ax.transAxes)
        return
    sp = p["field_speed"][()]
    cell = float(p.attrs["field_cell"])
    im = ax.imshow(sp, origin="lower", extent=(0, sp.shape[1] * cell, 0, sp.shape[0] * cell),
                   aspect="equal", cmap="viridis")
    fig.colorbar(im, ax=ax, label="|<v>| (d / tau)", shrink=0.8)
    if int(p.attrs.get("field_band_in_pile", 0)):
        cx = p["field_curve_x"][()]
        ax.plot(cx, p["field_curve10_y"][()], "w-", lw=1, label="> 1.1 bulk")
        ax.plot(cx, p["field_curve50_y"][()], "r-", lw=1, label="> 1.5 bulk")
        ax.legend(fontsize=6, loc="upper right")
    else:
        ax.text(0.5, 0.97, "pile too low for the bulk band\n(1.5a..2.5a): no 10% / 50% curves",
                ha="center", va="top", fontsize=7, transform=ax.transAxes,
                bbox=dict(facecolor="white", alpha=0.8, edgecolor="none"))
    ax.set_xlabel("x (d)")
    ax.set_ylabel("y (d)")


def deviation_openings(openings):
    """velocity_deviation.png's columns: 14 if swept else the one nearest 10, and 22 if
    swept else the largest (one column when only one opening was swept)."""
    second = 22.0 if 22.0 in openings else openings[-1]
    first = 14.0 if 14.0 in openings and second != 14.0 else nearest(openings, 10.0, exclude=(second,))
    return [first] if first == second else sorted([first, second])


def seed_field(runs):
    """The count-weighted mean over seeds of the per-cell time-averaged vx, vy (run.h5
    /field: per-cell means, NaN where a cell had no sample), the summed counts, the cell
    size and the mean pile surface (stress surface_mean over seeds, NaN if not measured)."""
    got = [r.run() for r in runs]
    got = [g for g in got if g["vx"] is not None and g["count"] is not None and g["count"].size]
    if not got:
        return None
    shape = got[0]["count"].shape
    got = [g for g in got if g["count"].shape == shape]
    cnt = sum(g["count"] for g in got)
    if not cnt.sum() > 0:
        return None
    with np.errstate(invalid="ignore", divide="ignore"):
        vx = sum(np.nan_to_num(g["vx"]) * g["count"] for g in got) / cnt
        vy = sum(np.nan_to_num(g["vy"]) * g["count"] for g in got) / cnt
    surf = np.nanmean([g["surface"] for g in got]) if any(np.isfinite(g["surface"]) for g in got) else np.nan
    par = got[0]["par"]
    return dict(vx=vx, vy=vy, count=cnt, cell=float(got[0]["field"].get("cell", 1.0)), surface=surf,
                width=float(par.get("width", shape[1])), opening=float(par.get("opening", 0.0)))


def pile_top(fd):
    """The top of the measured pile: the field's top or the pile's mean free surface during
    the steady window (run.h5 /stress surface_mean), whichever is lower; without the stress
    measurement, the highest row holding at least half the densest row's samples."""
    ny, cell = fd["count"].shape[0], fd["cell"]
    if np.isfinite(fd["surface"]):
        return min(ny * cell, fd["surface"]), "free surface"
    rows = fd["count"].mean(axis=1)
    full = np.nonzero(rows >= 0.5 * rows.max())[0] if rows.max() > 0 else []
    return ((full[-1] + 1) * cell if len(full) else ny * cell), "occupied field"


def deviation_blocks(fd, ytop):
    """Cell velocity minus the mean flow of its row (the count-weighted mean velocity of
    the row's cells with samples), over rows below ytop, averaged (count-weighted) in
    square blocks of b x b cells so that a row holds at most 24 arrows."""
    cnt, cell = fd["count"], fd["cell"]
    rows = max(1, int(ytop / cell))
    c = cnt[:rows]
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = np.sum(np.nan_to_num(fd["vx"][:rows]) * c, axis=1) / c.sum(axis=1)
        my = np.sum(np.nan_to_num(fd["vy"][:rows]) * c, axis=1) / c.sum(axis=1)
    dx = np.where(c > 0, np.nan_to_num(fd["vx"][:rows]) - mx[:, None], 0.0)
    dy = np.where(c > 0, np.nan_to_num(fd["vy"][:rows]) - my[:, None], 0.0)
    b = max(1, -(-c.shape[1] // 24))
    ny, nx = -(-rows // b), -(-c.shape[1] // b)
    X, Y, U, V = [], [], [], []
    for j in range(ny):
        for i in range(nx):
            w = c[j * b:(j + 1) * b, i * b:(i + 1) * b]
            if w.sum() <= 0:
                continue
            U.append((dx[j * b:(j + 1) * b, i * b:(i + 1) * b] * w).sum() / w.sum())
            V.append((dy[j * b:(j + 1) * b, i * b:(i + 1) * b] * w).sum() / w.sum())
            X.append((i * b + min(b, w.shape[1]) / 2.0) * cell)
            Y.append((j * b + min(b, w.shape[0]) / 2.0) * cell)
    return np.array(X), np.array(Y), np.array(U), np.array(V), b * cell


def deviation_data(st, openings):
    """{(series index, opening): (arrow blocks, top of the drawn rows, how the pile top was found,
    the seed-averaged field)} for every panel with field samples."""
    data = {}
    for i, s in enumerate(st.series):
        for a in openings:
            fd = seed_field(st.runs_of(s, a))
            if fd is None:
                continue
            ytop, how = pile_top(fd)
            half = 0.5 * ytop
            data[(i, a)] = (deviation_blocks(fd, half), half, how, fd)
    return data


def quiver_panel(ax, blocks, half, fd, vmax, norm):
    X, Y, U, V, size = blocks
    mag = np.hypot(U, V)
    q = ax.quiver(X, Y, U, V, mag, cmap="plasma", norm=norm, angles="xy", scale_units="xy",
                  scale=vmax / (0.9 * size) if vmax > 0 else 1.0, width=0.004)
    w, a = fd["width"], fd["opening"]
    ax.plot([0, w / 2 - a / 2], [0, 0], "k-", lw=3)
    ax.plot([w / 2 + a / 2, w], [0, 0], "k-", lw=3)
    ax.set_xlim(0, w)
    ax.set_ylim(-1, half + 0.5 * size)
    ax.set_aspect("equal")
    ax.set_xlabel("x (d)")
    ax.set_ylabel("y (d)")
    return q


def velocity_deviation(st):
    openings = st.openings()
    if not openings or not st.series:
        raise Skip("no series or openings in study.h5")
    cols = deviation_openings(openings)
    data = deviation_data(st, cols)
    if not data:
        raise Skip("no replica run.h5 with a sampled /field (vx, vy, count; hopper.field_every = 0?)")
    own = {i for i, s in enumerate(st.series) if float(s.attrs["mu_wall"]) == 0}
    groups = [sorted(own), [i for i in range(len(st.series)) if i not in own]]
    ratio = max(d[1] / d[3]["width"] for d in data.values())  # panel height / width (equal axes)
    fig, axes = plt.subplots(len(st.series), len(cols), squeeze=False, constrained_layout=True,
                             figsize=(5.2 * len(cols) + 1.6, len(st.series) * (5.2 * min(ratio, 2.0) + 1.1) + 0.8))
    for grp, word in zip(groups, ("mu_W = 0", "mu_W > 0 (shared)" if own else "every mu_W")):
        deviation_group(fig, axes, st, cols, data, grp, word)
    fig.suptitle("dev = time- and seed-averaged velocity minus the mean flow of its height (the row's "
                 "count-weighted mean velocity),\nlower half of the measured pile; arrow colour and length: |dev|",
                 fontsize=10)
    save(fig, st.out, "velocity_deviation.png")


def deviation_group(fig, axes, st, cols, data, rows, word):
    """The panels of one colour scale (rows = series indices) and their colour bar."""
    if not rows:
        return
    mags = [np.hypot(d[0][2], d[0][3]) for (i, a), d in data.items() if i in rows]
    vmax = max((float(m.max()) for m in mags if m.size), default=0.0) or 1.0
    norm = matplotlib.colors.Normalize(0.0, vmax)
    q = None
    for i in rows:
        for j, a in enumerate(cols):
            ax = axes[i][j]
            d = data.get((i, a))
            ax.set_title("%s, a = %g" % (series_name(st.series[i]), a), fontsize=8)
            if d is None:
                ax.text(0.5, 0.5, "no field samples\n(not swept, or no steady window)", ha="center",
                        va="center", transform=ax.transAxes)
                ax.set_axis_off()
                continue
            q = quiver_panel(ax, d[0], d[1], d[3], vmax, norm)
            ax.set_title("%s, a = %g; y < %.3g (half the %s)" % (series_name(st.series[i]), a, d[1], d[2]),
                         fontsize=8)
    if q is not None:
        fig.colorbar(q, ax=[axes[i][j] for i in rows for j in range(len(cols))], shrink=1.0,
                     label="|dev| (d/tau), %s" % word)


# ---------------------------------------------------------------- centre line and stress


def centreline(st):
    per_opening_panels(st, "centre_y", "centre_ay", "height above the base, y (d)",
                       "a_y = v_y dv_y/dy (g)", "centreline.png", title=", centre line |x - w/2| < 0.5")


def centreline_methods(st):
    """a_y along the centre line both ways, one panel per series: v_y dv_y/dy of the cell
    means (solid) and the tracked spheres' finite differences of positions (dashed), at
    the opening nearest 14 and the largest."""
    if not any_finite(st, "centre_ay_lagrangian"):
        raise Skip("no Lagrangian centre line in study.h5 (hopper.track_every = 0, or runs of a kdem "
                   "before 2026-12-24)")
    fig, axes = panel_grid(len(st.series))
    openings = st.openings()
    show = sorted({nearest(openings, 14.0), openings[-1]})
    for ax, s in zip(axes, st.series):
        pts = s["points"]
        for k in sorted(pts.keys(), key=int):
            p = pts[k]
            a = float(p.attrs["opening"])
            if a not in show or "centre_ay_lagrangian" not in p:
                continue
            c = st.opening_colour(a)
            ax.plot(p["centre_y"][()], p["centre_ay"][()], "-", color=c, label="a = %g, v dv/dy" % a)
            ax.plot(p["centre_y"][()], p["centre_ay_lagrangian"][()], "--", color=c,
                    label="a = %g, tracked spheres" % a)
        ax.axhline(-1.0, color="0.6", lw=0.8, ls=":")
        ax.set_xlabel("height above the base, y (d)")
        ax.set_ylabel("a_y (g)")
        ax.set_title(series_name(s) + ", centre line |x - w/2| < 0.5", fontsize=9)
        ax.legend(fontsize=6)
    save(fig, st.out, "centreline_methods.png")


def stress(st):
    if not any("stress_y" in s["points"][k] for s in st.series for k in s["points"].keys()):
        raise Skip("the runs did not measure the stress (hopper.stress_every = 0)")
    per_opening_panels(st, "stress_y", "stress_yy", "slab centre height, y (d)",
                       "sigma_yy, contact + kinetic (m g / d^2)", "stress.png",
                       title=", compressive > 0")


def scatter_replica(st):
    """The run of exit_scatter.png: the opening nearest KDEM_SCATTER_OPENING (14), then the
    mu_W nearest KDEM_SCATTER_MU_WALL (0.3), then the lowest seed."""
    if not st.replicas:
        raise Skip("no analysed replica with run.h5")
    want_a = float(os.environ.get("KDEM_SCATTER_OPENING", "14"))
    want_mu = float(os.environ.get("KDEM_SCATTER_MU_WALL", "0.3"))
    a = nearest(sorted({r.opening for r in st.replicas}), want_a)
    at_a = [r for r in st.replicas if r.opening == a]
    mu = nearest(sorted({r.mu_wall for r in at_a}), want_mu)
    return min((r for r in at_a if r.mu_wall == mu), key=lambda r: (r.seed, r.name))


def exit_scatter(st):
    rep = scatter_replica(st)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from kdem_plot import draw_exit_scatter  # installed beside this script
    with h5py.File(os.path.join(rep.folder, "run.h5"), "r") as f:
        if "/exit" not in f:
            raise Skip("%s/run.h5 has no /exit group" % rep.folder)
        g = abs(float(f["/parameters"].attrs.get("gravity_y", -1.0))) or 1.0
        fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
        sc = draw_exit_scatter(ax, f["/exit"], g, "exit samples, a = %g, mu_W = %g, seed %d (%s)"
                               % (rep.opening, rep.mu_wall, rep.seed, rep.name))
        if sc is None:
            plt.close(fig)
            raise Skip("%s recorded no exit samples (hopper.exit_samples = 0, or a kdem before them)"
                       % rep.name)
        fig.colorbar(sc, ax=ax, label="|v| = sqrt(2 g h) (d / tau)")
    save(fig, st.out, "exit_scatter.png")


FIGURES = (fill_a14, fill_mu0, dndt, flow_rate, flow_rate_gs, packing, packing_boxes, exit_speed, exit_scatter,
           exit_profiles, exit_collapse, collapse, velocity_fields, velocity_deviation, centreline, centreline_methods,
           stress)


def remove_stale(out, name):
    """A figure this run could not make is removed if an earlier run left one (it would
    show older data than study.h5 holds); returns a note saying so."""
    path = os.path.join(out, name + ".png")
    if not os.path.exists(path):
        return ""
    os.remove(path)
    return " (the older %s.png removed)" % name


def main(out):
    """Every figure; one that cannot be made is named with its reason. Exit status 1 only
    when a figure failed unexpectedly (a bug or an unreadable file), after all the others."""
    path = os.path.join(out, "study.h5")
    if not os.path.exists(path):
        sys.exit("kdem_study_plot: no study.h5 in %s" % out)
    failed = 0
    with h5py.File(path, "r") as f:
        st = Study(out, f)
        for fig in FIGURES:
            try:
                fig(st)
            except Skip as e:
                note("%s.png not written: %s%s" % (fig.__name__, e, remove_stale(out, fig.__name__)))
            except Exception as e:  # noqa: BLE001 -- the other figures are still made
                failed += 1
                note("%s.png failed%s: %s: %s\n%s" % (fig.__name__, remove_stale(out, fig.__name__),
                                                      type(e).__name__, e, traceback.format_exc(limit=3)))
            finally:
                plt.close("all")
    return 1 if failed else 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1]))
