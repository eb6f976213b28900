#!/usr/bin/env python3
"""A 3D view of a silo drain (docs/study.md, "From 2D to 3D")

  python3 tools/kdem_silo_view.py [--out VIEW.png] RUN_DIR

RUN_DIR is the output folder of a hopper run with hopper.orifice = "circle". The
figure is a cutaway of the spheres left in the silo: the half behind the vertical
plane through the orifice's axis (z >= depth / 2), drawn in 3D and coloured by
speed, beside the axial section of the time-averaged velocity field (run.h5
/field: |<v>| in the slab |z - depth/2| < d/2, with the flow's direction). The
base spheres are grey. The state drawn is the run's end (/final_state): run a
drain with a drain_max_time or drain_stop_fraction to see it mid-flow. Writes
RUN_DIR/silo_view.png unless --out says otherwise. Needs h5py and matplotlib.
"""
import os
import sys


def fail(message):
    sys.exit("kdem_silo_view.py: " + message)


def load(run_dir):
    try:
        import h5py
        import numpy as np
    except ImportError:
        fail("needs h5py and numpy (Debian: python3-h5py)")
    path = os.path.join(run_dir, "run.h5")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        fail("%s: %s (a hopper run's output folder?)" % (path, e))
    with f:
        par = dict(f["parameters"].attrs)
        orifice = par.get("orifice", b"slot")
        orifice = orifice.decode() if isinstance(orifice, bytes) else str(orifice)
        if orifice != "circle":
            fail("%s: hopper.orifice is %s, not circle: this view is of a silo" % (path, orifice))
        g = f["final_state"]
        x, v, t = g["x"][()], g["v"][()], g["type"][()]
        field = {k: f["field/" + k][()] for k in ("speed", "vx", "vy")} if "field" in f else None
        cell = float(f["field"].attrs["cell"]) if field else 1.0
    return par, np.asarray(x), np.asarray(v), np.asarray(t), field, cell


def draw(par, x, v, t, field, cell, out):
    import numpy as np
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        fail("needs matplotlib (Debian: python3-matplotlib)")
    width, depth, d = float(par["width"]), float(par["depth"]), float(par["diameter"])
    behind = x[:, 2] >= 0.5 * depth
    mobile, base = behind & (t == 1), behind & (t != 1)
    speed = np.linalg.norm(v, axis=1)
    fig = plt.figure(figsize=(12, 6))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    size = 4.0 * (40.0 / max(width, 1.0)) ** 2
    ax.scatter(x[base, 0], x[base, 2], x[base, 1], s=size, c="0.7", depthshade=False)
    sc = ax.scatter(x[mobile, 0], x[mobile, 2], x[mobile, 1], s=size, c=speed[mobile], cmap="viridis",
                    depthshade=False)
    ax.set_xlabel("x (d)")
    ax.set_ylabel("z (d)")
    ax.set_zlabel("y (d)")
    ax.set_xlim(0, width)
    ax.set_ylim(0, depth)
    ax.view_init(elev=15, azim=-75)
    ax.set_title("D = %g d, mu_W = %g: the half behind the axis (%d spheres left)" %
                 (float(par["opening"]), float(par["mu_wall"]), int(np.sum(t == 1))), fontsize=9)
    fig.colorbar(sc, ax=ax, shrink=0.6, label="|v| (d / tau)")
    bx = fig.add_subplot(1, 2, 2)
    if field is not None and np.isfinite(field["speed"]).any():
        ny, nx = field["speed"].shape
        im = bx.imshow(field["speed"], origin="lower", extent=[0, nx * cell, 0, ny * cell], cmap="viridis")
        yy, xx = np.mgrid[0:ny, 0:nx]
        step = max(1, nx // 20)
        bx.quiver((xx[::step, ::step] + 0.5) * cell, (yy[::step, ::step] + 0.5) * cell,
                  field["vx"][::step, ::step], field["vy"][::step, ::step], color="w", scale=None, width=0.003)
        fig.colorbar(im, ax=bx, shrink=0.8, label="|<v>| (d / tau)")
        bx.set_title("time-averaged velocity in the axial section |z - depth/2| < d/2", fontsize=9)
    else:
        bx.text(0.5, 0.5, "no velocity field in run.h5 (hopper.field_every = 0)", ha="center", va="center")
    bx.set_xlabel("x (d)")
    bx.set_ylabel("y (d)")
    fig.tight_layout()
    part = out + ".part.png"
    fig.savefig(part, dpi=110)
    os.replace(part, out)


def main(argv):
    out, args = None, []
    it = iter(argv)
    for a in it:
        if a == "--out":
            out = next(it, None) or fail("--out needs a file name")
        elif a.startswith("-"):
            fail("unknown option %s (usage: kdem_silo_view.py [--out VIEW.png] RUN_DIR)" % a)
        else:
            args.append(a)
    if len(args) != 1:
        fail("usage: kdem_silo_view.py [--out VIEW.png] RUN_DIR")
    par, x, v, t, field, cell = load(args[0])
    draw(par, x, v, t, field, cell, out or os.path.join(args[0], "silo_view.png"))


if __name__ == "__main__":
    main(sys.argv[1:])
