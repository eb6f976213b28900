#!/usr/bin/env python3
"""kdem accuracy's figure: OUT/accuracy.png from OUT/accuracy.csv and OUT/summary.json.

Log-log error against wall seconds, one line per case, precision and metric, with
the observed order of convergence (slope of log error against log dt) in the
legend. Mixed precision is drawn dotted beside double; the hopper's statistical
error is drawn dashed beside its flow-rate error.
"""
import csv
import json
import math
import os
import sys

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError as e:  # kdem accuracy reports the missing PNG and keeps the tables
    sys.exit(f"kdem accuracy plot: matplotlib is not available ({e})")


def main(out):
    rows = {}
    with open(os.path.join(out, "accuracy.csv"), newline="") as f:
        for r in csv.DictReader(f):
            err, wall = float(r["error"]), float(r["wall_seconds"])
            if not (math.isfinite(err) and math.isfinite(wall)) or err <= 0 or wall <= 0:
                continue  # exact (the finest hopper dt against itself) or failed: no log point
            rows.setdefault((r["case"], r["precision"], r["metric"]), []).append((wall, err, float(r["dt"])))
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    orders = {(o["case"], o.get("precision", "double"), o["metric"]): (o["order"], o["order_finest3"])
              for o in summary["orders"]}

    fig, ax = plt.subplots(figsize=(10, 7))
    # 20 distinct colours and one marker per case: up to ~25 lines share the axes.
    ax.set_prop_cycle(color=plt.get_cmap("tab20").colors)
    markers = {}
    for (case, precision, metric), pts in rows.items():
        pts.sort()
        key = (case, precision, metric)
        order, fine = orders.get(key, (None, None))
        name = f"{case} {precision} {metric}"
        if order is not None:
            label = f"{name} (order {order:.2f}" + (f", finest 3: {fine:.2f})" if fine is not None else ")")
        else:
            label = f"{name} (noise level, no order)"
        style = "--" if key not in orders else (":" if precision == "mixed" else "-")
        marker = markers.setdefault(case, "osD^v<>px*"[len(markers) % 10])
        ax.plot([p[0] for p in pts], [p[1] for p in pts], style, marker=marker, markersize=3, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall seconds (engine run)")
    ax.set_ylabel("relative error")
    rec = summary["recommended_dt"]
    precision = summary.get("recommended_precision", "double")
    ax.set_title("kdem work-precision (velocity Verlet); recommended: "
                 + (f"{precision}, dt {rec:.3g}" if rec is not None else "n/a"))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.01, 0.5))
    tmp = os.path.join(out, "accuracy.png.tmp")
    fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, os.path.join(out, "accuracy.png"))  # readers never see half a PNG
    print(os.path.join(out, "accuracy.png"))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: kdem_accuracy_plot.py OUT")
    main(sys.argv[1])
