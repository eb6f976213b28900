#!/usr/bin/env python3
"""The start-up transient of hopper drains: the outflow rate in bins of BIN tau
from the opening, for each run folder given (its run.h5 /timeseries), to choose
hopper.steady_after (docs/hopper.md "Measurements").

  /usr/bin/python3 bench/drain_transient.py [--bin 4] OUT [OUT ...]
"""
import argparse
import sys

import h5py
import numpy as np


def binned_rates(t, n, width):
    """(start, end, rate, N/N0 at start) for consecutive bins of `width` tau."""
    rows = []
    edges = np.arange(t[0], t[-1] + 1e-9, width)
    for a, b in zip(edges[:-1], edges[1:]):
        i, j = np.searchsorted(t, a), np.searchsorted(t, b)
        if j >= len(t) or t[j] == t[i]:
            break
        rows.append((a - t[0], b - t[0], (n[i] - n[j]) / (t[j] - t[i]), n[i] / n[0]))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", type=float, default=4.0, help="bin width in tau (default 4)")
    ap.add_argument("runs", nargs="+", help="hopper run folders (with run.h5)")
    args = ap.parse_args()
    for run in args.runs:
        try:
            with h5py.File(f"{run}/run.h5", "r") as f:
                t = f["timeseries/t"][:]
                n = f["timeseries/N"][:]
        except (OSError, KeyError) as e:
            sys.exit(f"drain_transient: {run}/run.h5: {e}")
        rows = binned_rates(t, n, args.bin)
        steady = [r[2] for r in rows[1:]]
        print(f"{run}: N0 {n[0]:.0f}, drain {t[-1] - t[0]:.1f} tau")
        print("   from     to   rate [1/tau]  N/N0")
        for a, b, rate, frac in rows:
            print(f"  {a:5.1f}  {b:5.1f}  {rate:10.2f}  {frac:6.3f}")
        if len(steady) > 1:
            print(f"  bins after the first: mean {np.mean(steady):.2f}, sd {np.std(steady, ddof=1):.2f}")


if __name__ == "__main__":
    main()
