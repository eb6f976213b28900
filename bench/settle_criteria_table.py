#!/usr/bin/env python3
"""The settle-criteria table of docs/hopper.md from bench/settle_criteria.sh's outputs.

    python3 bench/settle_criteria_table.py crit
Per run: settle rule and time, W with its batch-means error, the outlet packing
fraction, the drain's end and length, and the run's cost (particle-steps, wall).
Per criterion: mean W and phi over seeds with the seed-to-seed standard deviation.
"""
import json
import math
import pathlib
import sys


def main():
    root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "crit")
    rows, by = [], {}
    for s in sorted(root.glob("*/summary.json")):
        j = json.loads(s.read_text())
        name = s.parent.name
        crit = name.rsplit("-s", 1)[0]
        ps = j["wall_seconds"] * j["particle_steps_per_second"]
        rows.append((name, j["settle_reason"], j["settle_time"], j["flow_rate"], j["flow_rate_err"] or math.nan,
                     j["packing_fraction_outlet"] or math.nan, j["end_reason"], j["drain_time"], ps, j["wall_seconds"]))
        by.setdefault(crit, []).append((j["flow_rate"], j["packing_fraction_outlet"] or math.nan))
    print("| run | settle | settle time (tau) | W (spheres/tau) | phi outlet | drain end | drain (tau) | particle-steps | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.1f} | {r[3]:.3f} +- {r[4]:.3f} | {r[5]:.4f} | {r[6]} | {r[7]:.1f} | {r[8]:.3g} | {r[9]:.0f} |")
    print()
    print("| criterion | seeds | mean W | seed sd of W | mean phi | seed sd of phi |")
    print("|---|---|---|---|---|---|")
    for crit, v in sorted(by.items()):
        w = [a for a, _ in v]
        p = [b for _, b in v]
        sd = lambda x: (sum((a - sum(x) / len(x)) ** 2 for a in x) / (len(x) - 1)) ** 0.5 if len(x) > 1 else math.nan
        print(f"| {crit} | {len(v)} | {sum(w)/len(w):.3f} | {sd(w):.3f} | {sum(p)/len(p):.4f} | {sd(p):.4f} |")


if __name__ == "__main__":
    main()
